"""Batch pipeline: config loading, task planning, execution and progress reporting."""
