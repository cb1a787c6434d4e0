"""USD reading and authoring for the refit pipeline.

This package is the only place that imports ``pxr``; the geometry core never does.
Modules are grouped by domain:

- :mod:`.stage`: open source stages read-only and locked, units and up axis.
- :mod:`.mesh`: read Mesh prims (world-space points per time code, primvars, subsets).
- :mod:`.skel`: evaluate UsdSkel-skinned bodies per frame.
- :mod:`.layers`: author task files and assembly layers atomically.
- :mod:`.inspect`: the summary printed by ``refit-pipeline inspect``.
"""
