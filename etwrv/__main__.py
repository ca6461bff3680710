import sys

from etwrv.cli import main

sys.exit(main())
