"""The one error of environment building."""


class EnvSpecError(ValueError):
    """The environment (or a wrapper) could not be made; the message says which and why."""
