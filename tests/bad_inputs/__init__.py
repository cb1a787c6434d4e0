"""The bad-input corpus (issue #9): one small case per way an input can be wrong.

``cases.py`` holds the table; ``tests/test_bad_inputs.py`` runs every case through the
real CLI in a subprocess.
"""
