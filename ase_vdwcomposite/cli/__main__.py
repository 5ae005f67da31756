"""``python -m ase_vdwcomposite.cli``: the ``vdwcomposite`` command."""
import sys

from . import main

sys.exit(main())
