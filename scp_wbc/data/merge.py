"""One demonstration dataset from several: the episodes of each, in order, behind one another.

A policy trains on one replay buffer. Datasets recorded apart (more episodes under other stain
or start settings, another seed) are joined here when what a policy sees of them is the same:
the schema, the task and robot, the cameras (names, image size, field of view, framing) and the
recording rates. Their other attributes (seed, controller options, stain options, start spread)
may differ: each source's are kept in ``sources`` and every episode's record names its source
(``source``: index into ``sources``; ``source_episode``: its index there).

The merged dataset is written beside ``out`` and moved there when complete, so ``out`` holds
either nothing or every episode.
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

    Raises:
        ReplayBufferError: fewer than two sources, ``out`` exists or is one of them;
        SchemaMismatchError: the sources differ in schema or in one of :data:`SHARED_ATTRS`.
    """
    paths = [Path(s) for s in sources]
    out = Path(out)
    if len(paths) < 2:
        raise ReplayBufferError(f"merging needs at least two datasets, got {len(paths)}")
    if any(out.resolve() == p.resolve() for p in paths):
        raise ReplayBufferError(f"{out} is one of the datasets merged")
    if out.exists():
        raise ReplayBufferError(f"{out} exists; merge into a new --out")
    buffers = [ReplayBuffer.open(p, "r") for p in paths]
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
