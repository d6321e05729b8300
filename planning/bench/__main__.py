"""``python -m planning.bench DIR... [-o FILE]``: the combined table of benchmark outputs."""

import sys

from .command import main

sys.exit(main())
