"""``python -m calib_core …`` = ``gantrycal …`` (the command line lives in the ``cli`` package;
this entry module is the one place of calib_core that names it: the library never imports it)."""

import sys

from cli.main import main

sys.exit(main())
