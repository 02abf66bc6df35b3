"""The traverse simulator: a Mars-Yard-like field, ray-cast rendering, the approach scenario.

* :mod:`.terrain`, :mod:`.rocks`: heightfield with a far field, rocks with the Viking landing
  sites' size-frequency distribution (Golombek & Rapp 1997).
* :mod:`.texture`, :mod:`.render`: photo-based ground and rock albedo with mip-mapping, Lambertian
  shading with cast shadows, ray casting (Open3D) through the exact camera models, sensor noise.
* :mod:`.rover`: the default MER / Rocky 8 like rig.
* :mod:`.path`, :mod:`.motion`, :mod:`.scenario`: the route around rocks, the drifting pose
  estimate, and the single-command approach written as a traverse (``rovertrack simulate``).
* :mod:`.albedo`: ground and rock albedo from photographs (scikit-image's or a folder's).
* :mod:`.config`, :mod:`.field`: presets, YAML files and ``--set key=value`` overrides; the
  ``field`` preset's per-seed scene families (``docs/simulator.md``).

Nothing here imports open3d at import time.
"""
