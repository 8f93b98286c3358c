"""``python -m atlasnet_lib.paper``: see :mod:`atlasnet_lib.paper.cli`."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
