"""``python -m goatlab.cli``: the ``goatlab`` command."""

import sys

from goatlab.cli import main

sys.exit(main())
