"""Named exceptions of dvsa_bringup (bags, run folders, metrics): each message says what was wrong."""


class DvsaBringupError(Exception):
    """Base class of every error raised by dvsa_bringup."""


class BagError(DvsaBringupError):
    """Base class: a bag could not be written or read."""


class NotABagError(BagError):
    """A path that is not a rosbag2 folder (nor a run folder holding one, nor an .mcap/.db3 file)."""


class BagReadError(BagError):
    """A bag whose storage could not be read at all (not even its complete chunks)."""


class OutputExistsError(BagError):
    """The recorder's output folder exists already: a bag is never overwritten."""


class BagWriteError(BagError):
    """A bag that could not be opened, written, flushed or closed (the message says which and why)."""


class WriterOptionError(BagWriteError, ValueError):
    """A bag writer option out of range (unknown storage, flush period not > 0)."""


class RunFolderError(DvsaBringupError):
    """A run folder that cannot be created: the runs folder is not writable, or no free name is left."""


class UnsafeNameError(RunFolderError, BagError):
    """A run name or suffix that would leave the output folder (``..``, ``/``, a leading dot)."""


class MessageDefinitionError(BagError):
    """A message definition (``.msg`` file) needed to describe a recorded type was not found."""


class MetricsError(DvsaBringupError, ValueError):
    """Arrays handed to a metric with mismatched shapes, too few samples or invalid parameters."""
