import sys

from mjx_reorient.cli.main import main

sys.exit(main())
