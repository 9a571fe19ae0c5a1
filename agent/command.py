"""What every command module shares, onboard or not: the error that ends a command cleanly."""


class CliError(Exception):
    """A bad argument or unreadable input: printed as one line, exit code 2."""
