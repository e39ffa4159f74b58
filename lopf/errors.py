"""Errors a user can cause. The CLI turns each into one clear line and a non-zero exit."""


class LopfError(Exception):
    """Base of every error caused by a user's input (files, options, config)."""


class ConfigError(LopfError):
    """A config file or option that is not valid."""


class SourceError(LopfError):
    """A recording that cannot be read: names the file and, where known, the message or packet."""


class LabelError(LopfError):
    """A label file that cannot be read or does not match its recording."""
