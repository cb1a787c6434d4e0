"""``python -m refit_pipeline`` runs the CLI."""

import sys

from refit_pipeline.cli import main

if __name__ == "__main__":
    sys.exit(main())
