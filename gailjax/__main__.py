import sys

from gailjax.cli import main

sys.exit(main())
