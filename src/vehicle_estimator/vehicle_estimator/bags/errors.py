"""Exceptions of the bag tools. Every message names the file, topic or key concerned and, where
there is one, the list of valid choices (the topics a bag holds, the fields a type has)."""
from __future__ import annotations


class BagError(Exception):
    """Base class of the bag tools' errors."""


class BagNotFoundError(BagError, FileNotFoundError):
    """The bag path does not exist or holds no bag file."""


class BagFormatError(BagError, ValueError):
    """Not a readable bag: bad magic, unsupported storage or compression, unreadable metadata."""


class BagReadError(BagError):
    """A bag ended early or holds a damaged record. ``offset`` is how far (bytes) it was read,
    ``messages`` how many messages were read before, ``last_time_ns`` the log time of the last
    good message. Readers keep what they read before the damage."""

    def __init__(self, message: str, *, path: str = '', offset: int = 0, size: int = 0, messages: int = 0,
                 last_time_ns: int | None = None) -> None:
        super().__init__(message)
        self.path = path
        self.offset = offset
        self.size = size
        self.messages = messages
        self.last_time_ns = last_time_ns


class BagTruncatedError(BagReadError):
    """The file ends in the middle of a record (a recording that was cut off)."""


class BagCorruptError(BagReadError):
    """A record is malformed: impossible length, bad chunk compression or CRC."""


class TopicNotFoundError(BagError, LookupError):
    """A topic the mapping needs is not in the bag; the message lists the bag's topics."""


class FieldPathError(BagError, LookupError):
    """A field path does not exist in a message type; the message lists the fields there are."""


class SchemaError(BagError):
    """A channel's embedded message definition is missing, unparsable or conflicting."""


class MessageDecodeError(BagError):
    """Messages of a topic cannot be decoded with their definition."""


class MappingError(BagError, ValueError):
    """A mapping file (topic/field of each estimator input) is invalid."""


class BagDataError(BagError, ValueError):
    """A bag's contents cannot be used: no samples left, inputs never available, rates that do
    not fit the filter."""


class IdentifyError(BagError, ValueError):
    """Noise identification from bags is impossible (no ground truth, missing parameters, too
    short a run)."""
