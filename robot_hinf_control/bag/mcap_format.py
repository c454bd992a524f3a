"""The MCAP container, shared by the writer and the scanner: magic, opcodes, record framing,
the string / map encodings of the records' fields, and the compression of a file's first chunk.
"""

from __future__ import annotations

import os
import struct
from typing import Mapping


MAGIC = b'\x89MCAP0\r\n'

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_STATISTICS, OP_METADATA = 7, 8, 11, 12
OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = 13, 14, 15

_REC = struct.Struct('<BQ')
_MSG = struct.Struct('<BQHIQQ')  # opcode, length, channel, sequence, log_time, publish_time
MSG_HEADER_LEN = _MSG.size  # 31
_U16, _U32, _U64 = struct.Struct('<H'), struct.Struct('<I'), struct.Struct('<Q')


def chunk_compression(path: str | os.PathLike[str]) -> str:
    """Compression of the first chunk of an .mcap file ('' = none, or no chunk), by walking
    its top-level records up to the first chunk."""
    with open(path, 'rb') as f:
        f.seek(len(MAGIC))
        while True:
            head = f.read(9)
            if len(head) < 9:
                return ''
            op, ln = _REC.unpack(head)
            if op == OP_FOOTER:
                return ''
            if op == OP_CHUNK:
                body = f.read(48)
                if len(body) < 32:
                    return ''
                (n,) = _U32.unpack_from(body, 28)
                return body[32 : 32 + n].decode('utf-8', 'replace')
            f.seek(ln, 1)


# ----------------------------------------------------------------------------- helpers
def _s(text: str) -> bytes:
    b = text.encode('utf-8')
    return _U32.pack(len(b)) + b


def _map_ss(d: Mapping[str, str]) -> bytes:
    body = b''.join(_s(k) + _s(v) for k, v in d.items())
    return _U32.pack(len(body)) + body


def _record(op: int, content: bytes) -> bytes:
    return _REC.pack(op, len(content)) + content
