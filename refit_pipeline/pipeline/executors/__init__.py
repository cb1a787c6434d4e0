"""Execution back ends besides the local process pool (see :mod:`refit_pipeline.pipeline.runner`)."""
