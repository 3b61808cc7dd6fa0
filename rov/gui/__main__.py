"""`python -m rov.gui`: the operator station (same as `rov gui`)."""

import sys

from rov.gui.main import main

sys.exit(main())
