"""One demonstration dataset from several: the episodes of each, in order, behind one another.

A policy trains on one replay buffer. Datasets recorded apart (more episodes under other stain
or start settings, another seed) are joined here when what a policy sees of them is the same:
the schema, the task and robot, the cameras (names, image size, field of view, framing) and the
recording rates. Their other attributes (seed, controller options, stain options, start spread)
may differ: each source's are kept in ``sources`` and every episode's record names its source
(``source``: index into ``sources``; ``source_episode``: its index there).

The merged dataset is written beside ``out`` and moved there when complete, so ``out`` holds
either nothing or every episode. A merge into an ``out`` that already joins the same sources (by
fingerprint, in order) leaves it as it is, so a recipe can run the merge every time.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any, Callable, Sequence

from scp_wbc.data.replay_buffer import ReplayBuffer, ReplayBufferError, SchemaMismatchError

#: attributes every source must share: they fix what the policy observes and how it is timed
SHARED_ATTRS = ("schema", "task", "robot", "camera_names", "image_size", "camera_fovy_deg", "camera_framing",
                "low_dim_hz", "image_hz")


def merge_datasets(sources: Sequence[str | Path], out: str | Path,
                   progress: Callable[[int, int], None] | None = None) -> ReplayBuffer:
    """Write the episodes of ``sources`` (in order) to a new dataset at ``out``; returns it open
    for reading.

    When ``out`` is a merge of datasets with the fingerprints of ``sources``, in the same order, it
    is returned as it is (nothing is written).

    Raises:
        ReplayBufferError: fewer than two sources, ``out`` is one of them, or ``out`` exists and is
            not a merge of exactly these datasets as they are now;
        SchemaMismatchError: the sources differ in schema or in one of :data:`SHARED_ATTRS`.
    """
    paths = [Path(s) for s in sources]
    out = Path(out)
    if len(paths) < 2:
        raise ReplayBufferError(f"merging needs at least two datasets, got {len(paths)}")
    if any(out.resolve() == p.resolve() for p in paths):
        raise ReplayBufferError(f"{out} is one of the datasets merged")
    buffers = [ReplayBuffer.open(p, "r") for p in paths]
    if out.exists():
        return _existing_merge(out, paths, buffers)
    first = buffers[0]
    for p, rb in zip(paths[1:], buffers[1:]):
        diff = first.schema.diff(rb.schema)
        if diff:
            raise SchemaMismatchError(f"{p}: another schema than {paths[0]}: {'; '.join(diff)}")
        for key in SHARED_ATTRS:
            if first.attrs.get(key) != rb.attrs.get(key):
                raise SchemaMismatchError(f"{p}: attribute {key!r} is {rb.attrs.get(key)!r}, "
                                          f"{paths[0]} has {first.attrs.get(key)!r}")
    attrs: dict[str, Any] = {k: first.attrs[k] for k in SHARED_ATTRS if k in first.attrs and k != "schema"}
    attrs["generator"] = "merged"
    attrs["sources"] = [{"path": str(p), "fingerprint": rb.fingerprint(), "episodes": rb.n_episodes,
                         "attrs": {k: v for k, v in rb.attrs.items() if k not in ("episodes", "schema")}}
                        for p, rb in zip(paths, buffers)]
    partial = out.with_name(out.name + ".partial")
    if partial.exists():
        shutil.rmtree(partial)  # an earlier merge that did not finish
    total = sum(rb.n_episodes for rb in buffers)
    merged = ReplayBuffer.create(partial, attrs, first.schema)
    done = 0
    for k, rb in enumerate(buffers):
        for i in range(rb.n_episodes):
            ep = rb.get_episode(i)
            meta = {key: v for key, v in ep.meta.items() if key not in ("n_steps", "n_images")}
            merged.append_episode(ep.low_dim, ep.images, ep.obs_time, ep.obs_index,
                                  {**meta, "source": k, "source_episode": i})
            done += 1
            if progress is not None:
                progress(done, total)
    del merged
    partial.rename(out)
    return ReplayBuffer.open(out, "r")


def _existing_merge(out: Path, paths: Sequence[Path], buffers: Sequence[ReplayBuffer]) -> ReplayBuffer:
    """``out`` opened for reading when it joins ``buffers`` as they are now, else an error."""
    try:
        done = ReplayBuffer.open(out, "r")
    except ReplayBufferError as e:
        raise ReplayBufferError(f"{out} exists and is not a readable dataset ({e}); merge into a new --out") from e
    recorded = [src.get("fingerprint") for src in done.attrs.get("sources", [])] \
        if done.attrs.get("generator") == "merged" else None
    if recorded is None:
        raise ReplayBufferError(f"{out} exists and is not a merged dataset; merge into a new --out")
    now = [rb.fingerprint() for rb in buffers]
    if recorded != now:
        changed = [str(p) for p, a, b in zip(paths, recorded, now) if a != b]
        why = (f"{len(recorded)} datasets, not these {len(now)}" if len(recorded) != len(now)
               else f"other data than {', '.join(changed)} now holds")
        raise ReplayBufferError(f"{out} exists and was merged from {why}; merge into a new --out")
    return done
