"""The recording contract: names that the MCAP writer and every reader share.

The writer lives in ``jitterloop.services.runtime.recording`` and the readers
in ``jitterloop.analysis``; neither imports the other, so the names they must
agree on live here, beside the wire's other contracts.
"""

from __future__ import annotations

__all__ = ["METADATA_NAME", "RECORDING_FORMAT"]

#: Name of the MCAP metadata record that holds the run configuration.
METADATA_NAME = "jitterloop.run"

#: Format tag stored in that metadata record (``format``).
RECORDING_FORMAT = "jitterloop-recording/1"
