"""Memory structures of the ISAC architecture.

* :class:`SensoryEgoSphere` - short-term memory: percepts on a geodesic dome around the robot;
* :class:`WorkingMemory` - the few task chunks being acted on;
* :class:`LtmStore` - long-term memory (procedural, semantic, episodic) in one SQLite file.

Pure Python, numpy and sqlite3; every query result has a JSON-ready ``to_dict()``.
"""

from .ltm import (
    ID_PREFIX,
    MEMORIES,
    MIGRATIONS,
    SCHEMA_VERSION,
    Entry,
    LtmStore,
    array_to_npy,
    arrays_from_dict,
    npy_to_array,
)
from .ses import PerceptRecord, SensoryEgoSphere, SesNode, direction_from_azel, geodesic_sphere
from .wms import Chunk, WorkingMemory

__all__ = [
    "SensoryEgoSphere",
    "PerceptRecord",
    "SesNode",
    "geodesic_sphere",
    "direction_from_azel",
    "WorkingMemory",
    "Chunk",
    "LtmStore",
    "Entry",
    "MEMORIES",
    "ID_PREFIX",
    "SCHEMA_VERSION",
    "MIGRATIONS",
    "array_to_npy",
    "npy_to_array",
    "arrays_from_dict",
]
