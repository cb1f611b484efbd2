import sys

from LastWorkbench.cli.main import main

sys.exit(main())
