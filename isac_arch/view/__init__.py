"""``isac view``: the running group, or a recording of it, in the browser (Rerun's web viewer behind a gate).

The optional extra ``isac-arch[view]`` (rerun-sdk, aiohttp) brings what it needs; nothing of the core imports
this package. See ``docs/view.md``.
"""

from ._gate import COOKIE, REFUSED, STREAM_PATH, Gate, RrdStream
from ._scene import BodyScene, ViewFeed, blueprint
from ._serve import View, ViewError, feed_live, feed_recording

__all__ = ["BodyScene", "COOKIE", "Gate", "REFUSED", "RrdStream", "STREAM_PATH", "View", "ViewError", "ViewFeed", "blueprint", "feed_live",
           "feed_recording"]
