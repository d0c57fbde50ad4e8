import sys

from gatedepth.cli import main

sys.exit(main())
