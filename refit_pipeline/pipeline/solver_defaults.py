"""The refit engine settings a config's ``solver`` section starts from, as plain values.

One source for the config schema (:class:`~refit_pipeline.pipeline.config.SolverSpec`) and
for the one-off ``refit``, which needs no schema (and so does not import pydantic). The
engine's own settings (mode, clusters, max_iterations, tolerance, resolve_intersections) are
:class:`~refit_pipeline.RefitOptions`' defaults, where each is explained, copied here as
plain values because loading a config must not load the engine;
``tests/test_pipeline_config.py`` holds the two equal.
"""

#: solver settings of a config without a ``solver`` section, and of ``refit-pipeline refit``
SOLVER_DEFAULTS = {
    "mode": "full",
    "clusters": True,
    "max_iterations": 25,
    "tolerance": 5e-4,
    "resolve_intersections": True,
    # per_pose: each garment pose bound to its own source pose; first_pose: every pose bound
    # where the garment's first time sample binds (an animation then does not pop)
    "binding": "per_pose",
}


def options_from(options_class, settings: dict, **fixed):
    """An engine options dataclass (``RefitOptions``, ``TransferOptions``) from a config
    section's ``settings``: the keys that are fields of ``options_class`` and set (not None),
    then ``fixed``; anything else keeps the engine's default."""
    from dataclasses import fields

    names = {f.name for f in fields(options_class)} - set(fixed)
    return options_class(**{k: v for k, v in settings.items() if k in names and v is not None}, **fixed)
