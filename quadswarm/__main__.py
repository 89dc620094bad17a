import sys

from quadswarm.cli import main

sys.exit(main())
