"""Finalizing a bag whose writer was killed (the recorder's ``--recover``; like
``ros2 bag reindex`` for our layout): what a cut file still holds, rewritten by the writer.
"""

from __future__ import annotations

import os

import numpy as np
import yaml

from .mcap_format import chunk_compression
from .writer import BagWriter

__all__ = ['recover_bag']


def recover_bag(folder: str | os.PathLike) -> dict:
    """Finalize a bag whose writer was killed (like ``ros2 bag reindex``, for our layout).

    Every complete message of the cut ``.mcap`` file (including the complete records of a
    partly written last chunk) is rewritten, with its channels, schemas, QoS, type hashes and
    the ``custom_data`` of the last in-file ``rosbag2`` record / ``metadata.yaml``, into a
    finalized file of the same name (chunks compressed as the original's first chunk), and
    ``metadata.yaml`` is rebuilt. A file that is already
    finalized is left as it is (only ``metadata.yaml`` is rebuilt if missing). Returns the
    new BagMetadata dict. Raises ``reader.BagReadError`` for a corrupted (not merely cut)
    file."""
    from .mcap_scan import BagReadError, scan_mcap
    from .reader import _load_yaml_qos, _yaml

    folder = os.fspath(folder)
    files = sorted(f for f in os.listdir(folder) if f.endswith('.mcap'))
    if len(files) != 1:
        raise BagReadError(f'{folder}: recover_bag handles single-file bags; found {files}')
    name = files[0]
    path = os.path.join(folder, name)
    scan = scan_mcap(path)
    custom = {}
    for rec_name, meta in scan.metadata:
        if rec_name == 'rosbag2' and 'serialized_metadata' in meta:
            try:
                md = _yaml(meta['serialized_metadata'])
                if isinstance(md, dict) and isinstance(md.get('custom_data'), dict):
                    custom = dict(md['custom_data'])
            except yaml.YAMLError:
                pass
    mpath = os.path.join(folder, 'metadata.yaml')
    if os.path.isfile(mpath):
        try:
            with open(mpath, encoding='utf-8') as f:
                doc = _yaml(f.read())
            cd = doc['rosbag2_bagfile_information'].get('custom_data')
            if isinstance(cd, dict):
                custom.update({str(k): str(v) for k, v in cd.items()})
        except Exception:  # noqa: BLE001 - a snapshot cut mid-write is not fatal
            pass
    w = BagWriter(
        folder,
        exist_ok=True,
        file_name=name,
        tmp_suffix='.recovering',
        custom_data=custom,
        compression=chunk_compression(path) or 'none',
    )
    topic_of = {}
    try:
        for cid in sorted(scan.channels):
            topic, sid, enc, meta = scan.channels[cid]
            sch = scan.schemas.get(sid)
            if sch is None:
                continue
            w.add_topic(
                topic,
                sch[0],
                offered_qos_profiles=_load_yaml_qos(meta.get('offered_qos_profiles')),
                type_hash=meta.get('topic_type_hash', ''),
                definition=sch[2].decode('utf-8'),
                schema_encoding=sch[1],
            )
            w._topic(topic).serialization_format = enc
            topic_of[cid] = topic
        order = np.argsort(scan.log, kind='stable')
        for i in order.tolist():
            c = int(scan.ch[i])
            if c in topic_of:
                w.write_raw(topic_of[c], scan.payload(i), int(scan.log[i]), int(scan.pub[i]))
        return w.close()
    except BaseException:
        if not w.closed:
            w._f.close()
            try:
                os.remove(w._write_path)
            except OSError:
                pass
        raise
