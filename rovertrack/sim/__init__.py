"""The traverse simulator (terrain, rendering, scenarios); for now the default rover."""
