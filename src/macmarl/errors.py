"""User-facing errors. Each message says what is wrong and how to fix it; the CLI prints
them as one line without a traceback."""


class MacmarlError(Exception):
    """Base class of every error caused by user input (names, configs, actions, files)."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""
