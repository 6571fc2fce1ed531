"""User-facing errors: the CLI prints their message and exits with status 2."""


class UserError(Exception):
    """A mistake a user can make (bad path, bad config key, corrupt file); the message names it."""


def first_line(e: BaseException) -> str:
    """An exception in one line: its type and the first line of its message (libraries' messages
    run to many lines of context)."""
    text = str(e).strip()
    return f"{type(e).__name__}: {text.splitlines()[0]}" if text else type(e).__name__
