"""CI asset validation: ``refit-pipeline validate`` (docs/VALIDATE.md).

- :mod:`.checks`: pure numpy checks on arrays (topology, finiteness, degenerate faces,
  non-manifold edges, distance to a body, refit quality metrics).
- :mod:`.usd_validators`: the single-stage checks registered as ``pxr.UsdValidation``
  prim validators (keyword ``RefitPipeline``), so they run next to the built-in ones.
- :mod:`.worker`: validates one asset (or one garment fit / refit output) and prints a
  JSON result; run as a subprocess so a parser crash is a reported failure.
- :mod:`.runner`: validates a config or a stage, one subprocess per asset.
- :mod:`.report`: the results model, human summary, JUnit XML and JSON writers.
"""
