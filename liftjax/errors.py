"""User-facing errors: the CLI prints their message and exits with status 2."""


class UserError(Exception):
    """A mistake a user can make (bad path, bad config key, corrupt file); the message names it."""
