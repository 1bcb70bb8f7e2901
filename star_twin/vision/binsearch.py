"""The thesis's binary edge search (sec. 3.4), unrolled into lookup tables.

The search of one scan reads its nominal sample first; a bright probe moves the bright
end ``hi`` to it, a dark one the dark end ``lo``; the next probe is ``(lo + hi) // 2``;
it stops when the ends are neighbours (or after its iteration budget), and the edge is
the boundary before ``hi``. Which samples it reads depends only on what it read before,
so every scan's search is a fixed binary decision tree, known from the scan table
alone. :func:`unroll` writes the trees down; :class:`SearchTables` fuses them ``K``
levels at a time: a step gathers the ``2^K - 1`` samples its sub-tree can probe, packs
their dark/bright bits into a code, and looks up the node ``K`` levels down. The result
is the iterative search's, bit for bit: the bits of the samples off the path are read
but change no entry of the table.

Imports: numpy only (flight code).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

#: Levels of the search fused into one table look-up.
K = 3
#: Samples a fused step reads (a full sub-tree of depth K).
SUBTREE = (1 << K) - 1
#: Codes of one fused step: every dark/bright pattern of its samples.
CODES = 1 << SUBTREE
#: Ends of a fused step: the sub-tree's 2^K paths.
PATHS = 1 << K
_BIT = (1 << np.arange(SUBTREE)).astype(np.uint8)
#: The same, and no weight for the two ends read with the first step's samples.
_BIT_ENDS = np.r_[_BIT, 0, 0].astype(np.uint8)


def _paths() -> np.ndarray:
    """The path a fused step takes on each code (bit j: the sample at heap place j reads
    bright), as the place of its end among the sub-tree's 2^K ends, shape (CODES,). The
    same for every sub-tree: a node's children sit at heap places 2 j + 1 (dark) and
    2 j + 2 (bright), whatever the node."""
    codes = np.arange(CODES)
    j = np.zeros(CODES, np.intp)
    for _ in range(K):
        j = 2 * j + 1 + ((codes >> j) & 1)
    out = (j - SUBTREE).astype(np.int32)
    out.setflags(write=False)
    return out


#: Each code's path (:func:`_paths`).
_PATH = _paths()
#: How far an entry node's index is shifted in the walk (entry e travels as e * PATHS).
_SHIFT = K


@dataclass(frozen=True)
class Tree:
    """The unrolled searches of N scans: n nodes in all.

    Attributes
    ----------
    root : np.ndarray
        Each scan's first node, shape (N,), int.
    probe : np.ndarray
        Strip sample each node reads, shape (n,), int (a leaf: the scan's sample 0).
    child : np.ndarray
        Next node when the probe reads dark (column 0) or bright (column 1), shape (n, 2),
        int; a leaf is its own child.
    hi : np.ndarray
        Bright end at each node, shape (n,), int (the result at a leaf).
    scan : np.ndarray
        Scan of each node, shape (n,), int.
    level : np.ndarray
        Probes read before the node, shape (n,), int.
    leaf : np.ndarray
        Shape (n,), bool.
    """

    root: np.ndarray
    probe: np.ndarray
    child: np.ndarray
    hi: np.ndarray
    scan: np.ndarray
    level: np.ndarray
    leaf: np.ndarray


def unroll(lo0: np.ndarray, hi0: np.ndarray, nominal: int, iterations: int) -> Tree:
    """The search tree of every scan: ends ``lo0``, ``hi0`` (N,) strip indices, first
    probe ``nominal``, at most ``iterations`` probes (the iterative search's own steps)."""
    probe, child, hi_, scan, level, root = [], [], [], [], [], []

    def node(s: int, hi: int, k: int) -> int:
        """A new node of scan s with bright end hi after k probes (a leaf until it probes)."""
        i = len(probe)
        probe.append(0), child.append((i, i)), hi_.append(hi), scan.append(s), level.append(k)
        return i

    for s in range(len(lo0)):
        root.append(node(s, int(hi0[s]), 0))
        todo = [(root[-1], int(lo0[s]), int(hi0[s]), int(nominal))]       # (node, lo, hi, mid)
        while todo:
            i, lo, hi, mid = todo.pop()
            k = level[i]
            if k < iterations and hi - lo > 1:
                # a dark probe moves the dark end to it, a bright one the bright end
                dark, bright = node(s, hi, k + 1), node(s, mid, k + 1)
                probe[i], child[i] = mid, (dark, bright)
                todo += [(dark, mid, hi, (mid + hi) // 2), (bright, lo, mid, (lo + mid) // 2)]
    a = lambda v: np.array(v, np.intp)  # noqa: E731
    c = a(child).reshape(-1, 2)
    return Tree(a(root), a(probe), c, a(hi_), a(scan), a(level), c[:, 0] == np.arange(len(c)))


@dataclass(frozen=True)
class SearchTables:
    """The searches of a scan table, fused ``K`` levels per look-up (module docstring).

    Entry nodes ("super-nodes", S of them) are the tree nodes at a level that is a
    multiple of ``K``, and every leaf. Flat indices point into the strips (N, L)
    flattened, or into the full frame (rows, cols) flattened through the scan table.

    Attributes
    ----------
    root : np.ndarray
        Each scan's entry node times ``PATHS``, shape (N,), int.
    probe_strip, probe_image : np.ndarray
        Flat index of the ``SUBTREE`` samples an entry node's sub-tree reads (heap
        order: node j reads dark -> child 2 j + 1, bright -> 2 j + 2), shape (S, SUBTREE),
        int; ``probe_image`` is None when no scan table indices were given.
    root_strip, root_image : np.ndarray
        The same rows for each scan's first entry node, then the flat index of the scan's
        dark and bright end (one gather reads them all), shape (N, SUBTREE + 2), int.
    next : np.ndarray
        Entry node reached from entry node e by the sub-tree's path p (0..PATHS - 1, the
        code's ``_PATH``), times ``PATHS``, at index ``e * PATHS + p``, shape (S PATHS,),
        int32 (small: it stays in the cache).
    position : np.ndarray
        At a leaf entry node: the edge, ``start + step (hi - 0.5)``, scan-axis px,
        shape (S,), float64 (other entries unused).
    steps : int
        Fused look-ups to reach every leaf.
    """

    root: np.ndarray
    probe_strip: np.ndarray
    probe_image: np.ndarray | None
    root_strip: np.ndarray
    root_image: np.ndarray | None
    next: np.ndarray
    position: np.ndarray
    steps: int

    @staticmethod
    def build(lo0: np.ndarray, hi0: np.ndarray, nominal: int, iterations: int, start: np.ndarray,
              step: np.ndarray, length: int, flat_index: np.ndarray | None = None) -> "SearchTables":
        """Tables for scans with ends ``lo0``, ``hi0`` (N,), first probe ``nominal``, at
        most ``iterations`` probes, strips of ``length`` samples starting at ``start``
        (N,) px with ``step`` (N,) +-1; ``flat_index`` (N, L): strip sample -> pixel."""
        lo0, hi0 = np.asarray(lo0, np.intp), np.asarray(hi0, np.intp)
        root, heap_probe, heap_scan, nxt, hi, scan, steps = _fused(
            lo0.tobytes(), hi0.tobytes(), int(nominal), int(iterations))
        probe_strip = heap_scan * length + heap_probe
        # the edge lies on the boundary between the last dark and the first bright sample
        position = start[scan] + step[scan] * (hi - 0.5)
        ends_strip = np.arange(len(lo0))[:, None] * length + np.stack([lo0, hi0], 1)
        img = None if flat_index is None else np.asarray(flat_index).reshape(-1)
        probe_image = None if img is None else img[probe_strip]
        root_strip = np.hstack([probe_strip[root], ends_strip])
        return SearchTables(root * PATHS, probe_strip, probe_image, root_strip,
                            None if img is None else img[root_strip], nxt, position, steps)

    def walk(self, flat: np.ndarray, threshold: int, image: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Search ``flat`` (the strips (N, L), or with ``image`` the full frame, flattened,
        uint8): edge positions (N,) px (where not found: an arbitrary value) and found (N,) bool."""
        probe, rows = (self.probe_image, self.root_image) if image else (self.probe_strip, self.root_strip)
        first = flat.take(rows) >= threshold
        found = first[:, -1] > first[:, -2]             # dark end dark, bright end bright
        node = self.next.take(self.root + _PATH.take(first @ _BIT_ENDS))
        for _ in range(self.steps - 1):
            code = (flat.take(probe.take(node >> _SHIFT, axis=0)) >= threshold) @ _BIT
            node = self.next.take(node + _PATH.take(code))
        return self.position.take(node >> _SHIFT), found


@functools.lru_cache(maxsize=16)
def _fused(lo0: bytes, hi0: bytes, nominal: int, iterations: int):
    """The part of :meth:`SearchTables.build` that depends on the reaches alone (cached:
    every estimator of one configuration shares it; the arrays are read-only).

    Entry nodes are numbered: first those a step starts from (their rows of ``next``:
    the tree nodes at a multiple of K levels, and the leaves met before the last step),
    then the leaves only the last step ends on.

    Returns
    -------
    root (N,), heap_probe (R, SUBTREE) strip samples, heap_scan (R, 1) scans, next
    (R PATHS,) entry index times PATHS, hi (S,) bright end, scan (S,), steps.
    """
    t = unroll(np.frombuffer(lo0, np.intp), np.frombuffer(hi0, np.intp), nominal, iterations)
    depth = int(t.level[t.leaf].max())
    steps = max(1, -(-depth // K))
    met = -(-t.level // K)                            # the step whose walk ends on the node
    starts = (~t.leaf & (t.level % K == 0)) | (t.leaf & (met < steps))
    finals = t.leaf & ~starts
    entry = np.concatenate([np.flatnonzero(starts), np.flatnonzero(finals)])
    rows = int(starts.sum())
    index = np.full(t.probe.size, -1, np.intp)
    index[entry] = np.arange(entry.size)
    # the sub-tree below each starting node, heap order (a leaf repeats itself)
    heap = np.empty((rows, SUBTREE), np.intp)
    heap[:, 0] = entry[:rows]
    for j in range((SUBTREE - 1) // 2):
        heap[:, 2 * j + 1], heap[:, 2 * j + 2] = t.child[heap[:, j], 0], t.child[heap[:, j], 1]
    # the 2^K ends of every starting node's sub-tree, K levels down (a leaf stays)
    ends = heap[:, :1]
    for _ in range(K):
        ends = np.stack([t.child[ends, 0], t.child[ends, 1]], axis=2).reshape(rows, -1)
    ends = np.where(~t.leaf[heap[:, :1]], ends, heap[:, :1])
    nxt = (index[ends].reshape(-1) * PATHS).astype(np.int32)
    assert (nxt >= 0).all(), "a step must end on an entry node"
    out = (index[t.root], t.probe[heap], t.scan[heap[:, :1]], nxt, t.hi[entry], t.scan[entry], steps)
    for a in out[:-1]:
        a.setflags(write=False)
    return out
