"""The command line's bad-input errors, light enough for any module to raise: each is printed as
one line, exit status 2 (:func:`evaluation.cli.main`)."""


class ConfigError(ValueError):
    """A setting outside what is allowed; the message is one line saying both."""
