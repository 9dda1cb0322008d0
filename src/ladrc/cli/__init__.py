"""The ``ladrc`` command line (argparse; see :mod:`.main`)."""
