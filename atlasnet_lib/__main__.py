"""``python -m atlasnet_lib``: see :mod:`atlasnet_lib.cli`."""

import os
import sys

from .cli import main

if __name__ == "__main__":
    code = main()
    if int(os.environ.get("WORLD_SIZE", "1")) > 1:
        # A torchrun worker whose work is done (its process group destroyed, every file written by rename, its
        # output flushed here) leaves without the interpreter's teardown: there, torch's gloo backend can abort a
        # finished worker ("terminate called without an active exception"), and torchrun then reports the
        # whole run as failed. A worker that fails still raises above.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)
