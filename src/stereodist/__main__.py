import sys

from stereodist.cli.main import main

sys.exit(main())
