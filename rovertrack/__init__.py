"""rovertrack: re-run a planetary rover's target tracking offline.

The stages, in pipeline order (one sub-package each):

1. ``datasets``     read and write recorded or simulated traverses
2. ``calib``        camera models (CAHV, CAHVOR, CAHVORE, OpenCV pinhole), their files, stereo
3. ``pointing``     target designation, exact mast pointing, prediction with uncertainty
4. ``tracking``     NCC search and pyramidal affine Lucas-Kanade
5. ``handoff``      mast dense stereo reprojected into the body cameras
6. ``registration`` point-cloud registration
7. ``navigation``   traversability, arcs
8. ``placement``    the instrument arm (URDF, Pinocchio), surface normal, base placement
9. ``evaluation``   metrics, overlays, reports, videos

``geometry`` (SE(3), rotations, frame graph) sits under all of them.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
