"""A TensorBoard event file written in the calling thread, with a vectorised CRC-32C.

tensorboard's own writer (``EventFileWriter``) hands every event to a thread that computes the records' masked
CRC-32C in pure Python while holding the GIL, and a run that logs a ~4 kB sample every 10th controller period
waits for it (docs/performance.md, "Logging on and off"). Here the record is written where the event is made, and the
checksum is a few NumPy operations:
the CRC is linear over GF(2), so the register after a message is its initial value's part XOR every byte's part,
and a byte's part depends on the byte and on how many bytes follow it. The tables are small (~40 kB), so that
checksumming a sample does not evict a running period's caches (a table over every distance, 8 MB, would). The
file is the same TFRecord format (length, masked CRC of the length, data,
masked CRC of the data).
"""

from __future__ import annotations

import functools
import itertools
import os
import socket
import struct
import time

import numpy as np
from tensorboard.compat.proto.event_pb2 import Event

__all__ = ["EventFile", "masked_crc32c"]

_POLY = 0x82F63B78  # CRC-32C (Castagnoli), reflected
_BLOCK = 64  # bytes per block: a message's blocks are checksummed together, then combined pairwise


def _step(registers: np.ndarray) -> np.ndarray:
    """The registers after one more zero byte (a reflected CRC's step; linear over GF(2) in the register)."""
    return _T[registers & np.uint32(0xFF)] ^ (registers >> np.uint32(8))


def _byte_table() -> np.ndarray:
    """T[v] [256] uint32: the register after byte v from 0 (a reflected CRC's usual table; T[a ^ b] = T[a] ^ T[b])."""
    t = np.arange(256, dtype=np.uint32)
    for _ in range(8):
        t = np.where(t & 1, (t >> 1) ^ np.uint32(_POLY), t >> 1).astype(np.uint32)
    return t


_T = _byte_table()
# _IN_BLOCK[r, v]: the register's part from byte v at offset r of a block, at the block's end: T[v] after the block's
# remaining _BLOCK - 1 - r zero bytes. [_BLOCK, 256], 16 kB: small, so that a checksum does not evict a run's caches.
_IN_BLOCK = np.empty((_BLOCK, 256), dtype=np.uint32)
_IN_BLOCK[-1] = _T
for _r in range(_BLOCK - 2, -1, -1):
    _IN_BLOCK[_r] = _step(_IN_BLOCK[_r + 1])
# _SKIP[k][j, v]: the part of a register's byte j of value v after 2^k zero bytes (k >= 2): the register's bytes are
# consumed as message bytes would be, byte j followed by 2^k - 1 - j zero bytes. 4 kB each, made as needed.
_SKIP: dict[int, np.ndarray] = {2: np.stack([_IN_BLOCK[_BLOCK - 4 + j] for j in range(4)])}


def _skip_table(k: int) -> np.ndarray:
    """_SKIP[k], made from _SKIP[k - 1] if needed."""
    if k not in _SKIP:
        half = _skip_table(k - 1)
        _SKIP[k] = _skip(k - 1, half)  # Z^(2^k - 1 - j) T = Z^(2^(k-1)) (Z^(2^(k-1) - 1 - j) T)
    return _SKIP[k]


def _skip(k: int, registers: np.ndarray) -> np.ndarray:
    """``registers`` (uint32, any shape) after 2^k zero bytes (k >= 2)."""
    table = _skip_table(k)
    out = table[0][registers & np.uint32(0xFF)]
    for j in range(1, 4):
        out ^= table[j][(registers >> np.uint32(8 * j)) & np.uint32(0xFF)]
    return out


@functools.lru_cache(maxsize=64)
def _of_initial(length: int) -> int:
    """The register's part from its initial value ~0 after ``length`` bytes (by the binary digits of the length)."""
    register = np.array(0xFFFFFFFF, dtype=np.uint32)
    for _ in range(length % 4):
        register = _step(register)
    for k in range(2, length.bit_length()):
        if length >> k & 1:
            register = _skip(k, register)
    return int(register)


def masked_crc32c(data: bytes) -> int:
    """The masked CRC-32C of ``data`` that TFRecord files store (tensorboard's ``masked_crc32c``, the same value).

    The register after the message is its initial value's part XOR every byte's part; a block's bytes are taken
    together (one gather over :data:`_IN_BLOCK`), and the blocks are combined pairwise, the earlier of each pair
    moved past the later one's bytes (:func:`_skip`). Leading zero bytes have no part, so the message is padded in
    front to whole blocks."""
    n = len(data)
    register = _of_initial(n)
    if n:
        message = np.frombuffer(data, dtype=np.uint8)
        pad = -n % _BLOCK
        if pad:
            message = np.concatenate((np.zeros(pad, dtype=np.uint8), message))
        blocks = np.bitwise_xor.reduce(_IN_BLOCK[np.arange(_BLOCK), message.reshape(-1, _BLOCK)], axis=1)
        k = _BLOCK.bit_length() - 1  # a block's length is 2^k bytes
        while len(blocks) > 1:
            if len(blocks) % 2:  # a zero block in front: no part, the others keep their distances to the end
                blocks = np.concatenate((np.zeros(1, dtype=np.uint32), blocks))
            blocks = _skip(k, blocks[0::2]) ^ blocks[1::2]
            k += 1
        register ^= int(blocks[0])
    crc = register ^ 0xFFFFFFFF
    return ((((crc >> 15) | (crc << 17)) & 0xFFFFFFFF) + 0xA282EAD8) & 0xFFFFFFFF


_FILES = itertools.count()


class EventFile:
    """An event file in ``log_dir`` named as tensorboard names its own: what torch's ``FileWriter`` needs of its
    ``event_writer`` (``add_event``, ``flush``, ``close``, ``get_logdir``), without a thread.

    Events are serialised when they are added and written, with their checksums, at :meth:`flush` (the logger
    flushes every ``logger.flush_s`` seconds of wall time, and at the end of a run): a run's host code between two
    controller periods is then a few appends, and the checksums are computed together, with their tables and code in
    the caches (between periods, the period's kernels have evicted them)."""

    def __init__(self, log_dir: str | os.PathLike) -> None:
        self.log_dir = str(log_dir)
        os.makedirs(self.log_dir, exist_ok=True)
        name = f"events.out.tfevents.{int(time.time()):010d}.{socket.gethostname()}.{os.getpid()}.{next(_FILES)}"
        self.path = os.path.join(self.log_dir, name)
        self._file = open(self.path, "wb")
        self._pending: list[bytes] = []
        self.add_event(Event(wall_time=time.time(), file_version="brain.Event:2"))
        self.flush()

    def get_logdir(self) -> str:
        return self.log_dir

    def add_event(self, event: Event) -> None:
        """Append ``event`` (written as one record at the next :meth:`flush`)."""
        self.add_serialized(event.SerializeToString())

    def add_serialized(self, data: bytes) -> None:
        """Append a serialised ``Event`` (written as one record at the next :meth:`flush`)."""
        self._pending.append(data)

    def flush(self) -> None:
        """Write the pending events, each as a TFRecord (length, its masked CRC-32C, data, its masked CRC-32C)."""
        records = []
        for data in self._pending:
            header = struct.pack("<Q", len(data))
            records += (header, struct.pack("<I", masked_crc32c(header)), data, struct.pack("<I", masked_crc32c(data)))
        self._pending = []
        self._file.write(b"".join(records))
        self._file.flush()

    def close(self) -> None:
        self.flush()
        self._file.close()
