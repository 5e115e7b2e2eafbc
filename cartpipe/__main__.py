import sys

from cartpipe.cli import main

sys.exit(main())
