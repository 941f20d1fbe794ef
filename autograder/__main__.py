"""`python -m autograder ...`: see autograder/cli.py, or `python -m autograder --help`."""

import sys

from autograder.cli import main

sys.exit(main())
