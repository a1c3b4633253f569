"""Named exceptions shared by every dvsa package."""


class ConfigError(ValueError):
    """A parameter file or parameter value that cannot be used."""
