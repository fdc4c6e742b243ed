import sys

from facemesh.cli import main

sys.exit(main())
