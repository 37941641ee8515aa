import sys

from lanechange.cli import main

sys.exit(main())
