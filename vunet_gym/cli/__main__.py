"""``python -m vunet_gym.cli``: the ``vunet-gym`` command."""

import sys

from vunet_gym.cli.main import main

sys.exit(main())
