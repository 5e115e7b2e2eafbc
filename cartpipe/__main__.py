import sys

from cartpipe.apps.cli import main

sys.exit(main())
