import sys

from atloc.cli import main

sys.exit(main())
