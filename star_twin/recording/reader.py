"""Reading run recordings (.rrd) back: rows per entity, and truncation decided from the file.

Split from :mod:`star_twin.recording.recorder` (the writer), which re-exports these names.
"""
from __future__ import annotations

import os
import struct
import tempfile
import warnings
from collections import Counter
from pathlib import Path

from star_twin.core.errors import InputError

TIMELINE = "sim_time"


# ---------------------------------------------------------------------- reading
_RRD_MAGIC = b"RRF2"
_RRD_HEADER_LEN = 12      # FourCC "RRF2" + crate version (4) + encoding options (4)
_MSG_HEADER = struct.Struct("<QQ")   # message kind, payload length (bytes)


def complete_prefix_length(path) -> int | None:
    """Length of the longest prefix of an .rrd file made of whole messages.

    Walks the RRF2 stream framing of rerun 0.41 to 0.46 (12-byte file header, then per message a
    little-endian u64 kind and u64 payload length; kind 0 is the footer).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    int or None
        Byte length of the complete prefix (equal to the file size for a
        closed or cleanly flushed file), or None if it is not an RRF2 stream.
    """
    size = os.path.getsize(path)
    with open(path, "rb") as fh:
        head = fh.read(_RRD_HEADER_LEN)
        if len(head) < _RRD_HEADER_LEN or head[:4] != _RRD_MAGIC:
            return None
        off = _RRD_HEADER_LEN
        while off + _MSG_HEADER.size <= size:
            fh.seek(off)
            kind, n = _MSG_HEADER.unpack(fh.read(_MSG_HEADER.size))
            if kind == 0:          # footer: the file was closed properly
                return size
            if off + _MSG_HEADER.size + n > size:
                break
            off += _MSG_HEADER.size + n
    return off


def _count_chunks(path: Path, timeline: str, static: bool) -> dict[str, int]:
    from rerun.chunk import RrdReader

    counts: Counter[str] = Counter()
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*no footer.*")
        for chunk in RrdReader(path).stream():
            entity = chunk.entity_path.lstrip("/")
            if entity.startswith("__"):          # rerun's own (recording properties)
                continue
            if static:
                if chunk.is_static:
                    counts[entity] += chunk.num_rows
            elif not chunk.is_static and timeline in chunk.timeline_names:
                counts[entity] += chunk.num_rows
    return dict(sorted(counts.items()))


def read_back(path, *, timeline: str = TIMELINE, static: bool = False,
              salvage: bool = True) -> dict[str, int]:
    """Count the rows logged per entity in a recording, with rerun's own reader.

    Whether the file is truncated is decided from the file itself
    (:func:`complete_prefix_length` against its size), never from rerun's
    reader failing or not: rerun 0.41 fails on a cut-off last message, 0.46
    skips it with a warning of its own, and this function behaves the same on
    both. A truncated file is read through its complete prefix only.

    Parameters
    ----------
    path : str or Path
        An ``.rrd`` file, closed or left behind by a killed run.
    timeline : str
        Count the temporal rows indexed on this timeline.
    static : bool
        Count the static rows (logged once, e.g. ``world/target``) instead.
    salvage : bool
        If the file ends in a partially written message (a run killed while
        writing), read its complete prefix (a ``RuntimeWarning`` says so);
        if False, such a file raises :class:`InputError`.

    Returns
    -------
    dict of str to int
        Entity path (no leading ``/``; rerun-internal ``__*`` entities left
        out) -> number of rows, e.g. ``{"camera/image": 10, "events": 3, ...}``.
        One row per ``log`` call on that entity.

    Raises
    ------
    star_twin.core.errors.InputError
        Missing file, not a readable rerun recording, or (``salvage=False``)
        a truncated one.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: recording not found" + (" (it is a folder)" if p.is_dir() else ""))
    try:
        size = p.stat().st_size
        n = complete_prefix_length(p)
    except OSError as e:
        raise InputError(f"{p}: cannot read the recording ({e.strerror})") from None
    if n is None or n <= _RRD_HEADER_LEN:
        raise InputError(f"{p}: not a readable rerun recording (no RRF2 stream header or no "
                         f"complete message in its {size} bytes)")
    try:
        if n == size:
            return _count_chunks(p, timeline, static)
        if not salvage:
            raise InputError(f"{p}: truncated recording: only the first {n} of {size} bytes are "
                             "whole messages (run killed while writing?)")
        with tempfile.TemporaryDirectory() as tmp:
            cut = Path(tmp) / p.name
            with open(p, "rb") as src, open(cut, "wb") as dst:
                dst.write(src.read(n))
            counts = _count_chunks(cut, timeline, static)
    except (RuntimeError, ValueError, OSError) as err:
        msg = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise InputError(f"{p}: not a readable rerun recording ({msg})") from None
    warnings.warn(f"{p}: truncated recording (run killed while writing?); "
                  f"read its first {n} of {size} bytes", RuntimeWarning, stacklevel=2)
    return counts


def _first(rb, column: str):
    """The first value of a blueprint column (a list of one string, or of strings), or None."""
    i = rb.schema.get_field_index(column)
    if i < 0:
        return None
    vals = rb.column(i).to_pylist()
    return vals[0] if vals else None


def blueprint_views(path) -> list[dict]:
    """The views of the blueprint stored in a recording, read with rerun's own reader.

    Parameters
    ----------
    path : str or Path
        A closed ``.rrd`` file with a default blueprint (every :class:`RunRecorder` file).

    Returns
    -------
    list of dict
        One dict per view, sorted by name: ``name`` (the panel title), ``kind`` (rerun's
        class: ``"2D"``, ``"3D"``, ``"TimeSeries"``, ``"TextLog"``...), ``origin`` (the
        entity path it shows) and ``contents`` (its list of content queries).

    Raises
    ------
    star_twin.core.errors.InputError
        Missing or unreadable file, or no blueprint in it.
    """
    from rerun.chunk import RrdReader

    p = Path(path)
    try:
        reader = RrdReader(p)
        stores = reader.blueprints()
        if not stores:
            raise InputError(f"{p}: the recording holds no blueprint")
        views: dict[str, dict] = {}
        for chunk in reader.stream(store=stores[0]):
            parts = chunk.entity_path.strip("/").split("/")
            if parts[0] != "view" or len(parts) < 2:
                continue
            rb = chunk.to_record_batch()
            v = views.setdefault(parts[1], {})
            for key, column in (("name", "ViewBlueprint:display_name"),
                                ("kind", "ViewBlueprint:class_identifier"),
                                ("origin", "ViewBlueprint:space_origin"),
                                ("contents", "ViewContents:query")):
                val = _first(rb, column)
                if val is not None:
                    v[key] = list(val) if key == "contents" else (val[0] if isinstance(val, list) else val)
    except (RuntimeError, ValueError, OSError) as err:
        raise InputError(f"{p}: cannot read its blueprint ({str(err).strip().splitlines()[0]})") from None
    return sorted((v for v in views.values() if "kind" in v), key=lambda v: str(v.get("name")))
