"""The refit engine settings a config's ``solver`` section starts from, as plain values.

One source for the config schema (:class:`~refit_pipeline.pipeline.config.SolverSpec`) and
for the one-off ``refit``, which needs no schema (and so does not import pydantic).
"""

#: solver settings of a config without a ``solver`` section, and of ``refit-pipeline refit``
SOLVER_DEFAULTS = {
    "mode": "full",
    "clusters": True,
    "max_iterations": 25,
    # 5e-4 of the garment's bbox diagonal: under 1 mm from a tight fit on the sample garments,
    # no extra frame-to-frame change (docs/BENCHMARKS.md "Tolerance and rounds")
    "tolerance": 5e-4,
    # the intersection post-pass (see docs/BENCHMARKS.md)
    "resolve_intersections": True,
    # per_pose: each garment pose bound to its own source pose; first_pose: every pose bound
    # where the garment's first time sample binds (an animation then does not pop)
    "binding": "per_pose",
}
