"""The exceptions fdrender raises; only the command line (fdrender.cli) turns them into exit codes."""


class FdrenderError(Exception):
    """Base of every error fdrender reports to a user (exit code 1, no traceback)."""


class SceneError(FdrenderError):
    """The scene file is malformed or a value is invalid; the message lists every problem."""


class VolumeError(FdrenderError):
    """The volume file cannot be read or holds data fdrender cannot render."""


class OutputError(FdrenderError):
    """An output file cannot be written."""


class ResourceError(FdrenderError):
    """The scene needs more memory than the machine (or the configured budget) offers."""


class ClusterError(FdrenderError):
    """A cluster cannot be started or reached, or its workers cannot see the shared spectrum."""


class CacheError(FdrenderError):
    """The spectrum cache folder cannot be trusted (another user could write it), as ssh refuses such key files."""


class FdrenderWarning(UserWarning):
    """Something the user should know that does not stop the render (the CLI prints it on stderr)."""
