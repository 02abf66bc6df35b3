"""Command-line interface: thin click wrappers over the library (the only place importing click)."""
