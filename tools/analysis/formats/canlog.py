"""The names ``formats/canlog.py`` had when it held the three CAN log readers in one module, for
callers outside this repository: each now lives in its format's module (see
:mod:`tools.analysis.formats`). New code imports from there.
"""

from tools.analysis.formats import CanLogReader
from tools.analysis.formats.asc import ASC_ERR_RE, ASC_FD_RE, ASC_RE, ASC_STRUCTURE_RE
from tools.analysis.formats.blf import MAX_RUNS
from tools.analysis.formats.candump import CANDUMP_RE
from tools.analysis.formats.frames import BLOCK_BYTES, CAN_ERR_FLAG, ERR, EXT, FD, RTR, FrameBatch, LogReadError

__all__ = ["ASC_ERR_RE", "ASC_FD_RE", "ASC_RE", "ASC_STRUCTURE_RE", "BLOCK_BYTES", "CANDUMP_RE", "CAN_ERR_FLAG",
           "ERR", "EXT", "FD", "MAX_RUNS", "RTR", "CanLogReader", "FrameBatch", "LogReadError"]
