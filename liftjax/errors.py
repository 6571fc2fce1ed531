"""User-facing errors: the CLI prints their message and exits with status 2 (130 for Ctrl-C)."""


class UserError(Exception):
    """A mistake a user can make (bad path, bad config key, corrupt file); the message names it."""


class Interrupted(Exception):
    """Ctrl-C during a command, with what it kept (the message); the CLI prints it in one line."""


def first_line(e: BaseException) -> str:
    """An exception in one line: its type and the first line of its message (libraries' messages
    run to many lines of context)."""
    text = str(e).strip()
    return f"{type(e).__name__}: {text.splitlines()[0]}" if text else type(e).__name__
