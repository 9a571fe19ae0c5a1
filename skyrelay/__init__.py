"""The ``skyrelay`` command line (``skyrelay.cli``)."""
