"""Zarr replay buffer holding demonstration episodes (Diffusion-Policy layout).

Layout of the root group at ``path`` (a directory store)::

    attrs: schema, task, robot, camera_names, image_size, low_dim_hz, image_hz, episodes: [meta, ...]
    data/<name>      (T, ...)      low-dim stream (e.g. 120 Hz), concatenated over episodes
    obs/<camera>     (K, H, W, 3)  uint8 image stream (e.g. 10 Hz), concatenated over episodes
    obs/obs_time     (K,) float64  episode-relative time of each image, s
    obs/obs_index    (K,) int64    GLOBAL index into data/* of the low-dim sample aligned with each image
    meta/episode_ends      (E,) int64  cumulative ends into data/*
    meta/obs_episode_ends  (E,) int64  cumulative ends into obs/*

Writes are per episode and atomic: the payload arrays are appended first, then
``attrs["episodes"]``, then ``meta/obs_episode_ends`` and finally ``meta/episode_ends`` (the
commit point). On open, anything beyond the last committed episode is ignored (read mode)
or truncated away (write modes), so a crash in the middle of an append loses only that
episode.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import zarr

from scp_wbc.config import json_default

SCHEMA_ID = "scp-wbc/demos/1"

#: Attributes the buffer manages itself (not settable through ``create(attrs=...)``).
_MANAGED_ATTRS = ("schema", "episodes")
_OBS_TIME = "obs_time"
_OBS_INDEX = "obs_index"


class ReplayBufferError(ValueError):
    """The buffer on disk or the data given to it is invalid."""


class SchemaMismatchError(ReplayBufferError):
    """The buffer at a path does not have the expected schema."""


@dataclass(frozen=True)
class ArraySpec:
    """Per-sample shape (without the leading time axis) and numpy dtype name of one array."""

    shape: tuple[int, ...]
    dtype: str

    def to_json(self) -> dict[str, Any]:
        return {"shape": list(self.shape), "dtype": np.dtype(self.dtype).name}


@dataclass(frozen=True)
class BufferSchema:
    """Names, per-sample shapes and dtypes of the low-dim and image arrays of a buffer.

    ``name`` is stored as ``attrs["schema"]``; ``images`` keys are the camera names.
    """

    low_dim: dict[str, ArraySpec]
    images: dict[str, ArraySpec]
    name: str = SCHEMA_ID

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "low_dim": {k: v.to_json() for k, v in sorted(self.low_dim.items())},
            "images": {k: v.to_json() for k, v in sorted(self.images.items())},
        }

    def diff(self, other: "BufferSchema") -> list[str]:
        """Human-readable differences between ``self`` (expected) and ``other`` (found)."""
        out = []
        if self.name != other.name:
            out.append(f"schema name: expected {self.name!r}, found {other.name!r}")
        for group, a, b in (("data", self.low_dim, other.low_dim), ("obs", self.images, other.images)):
            for k in sorted(set(a) | set(b)):
                if k not in b:
                    out.append(f"{group}/{k}: missing")
                elif k not in a:
                    out.append(f"{group}/{k}: unexpected array")
                elif a[k].to_json() != b[k].to_json():
                    out.append(f"{group}/{k}: expected {a[k].to_json()}, found {b[k].to_json()}")
        return out


def demos_schema(n_joints: int, camera_names: list[str] | tuple[str, ...],
                 image_size: tuple[int, int]) -> BufferSchema:
    """The standard demonstration schema (see module docstring and the Dataset interface).

    Args:
        n_joints: number of arm joints.
        camera_names: camera names, one image array each.
        image_size: (height, width) in pixels.
    """
    h, w = int(image_size[0]), int(image_size[1])
    n = int(n_joints)
    low = {
        "tool_pos": ArraySpec((3,), "float32"),
        "tool_quat": ArraySpec((4,), "float32"),
        "joint_pos": ArraySpec((n,), "float32"),
        "joint_vel": ArraySpec((n,), "float32"),
        "joint_torque": ArraySpec((n,), "float32"),
        "force_est": ArraySpec((), "float32"),
        "force_gt": ArraySpec((), "float32"),
        "in_contact": ArraySpec((), "bool"),
        "time": ArraySpec((), "float64"),
    }
    imgs = {c: ArraySpec((h, w, 3), "uint8") for c in camera_names}
    return BufferSchema(low_dim=low, images=imgs)


@dataclass
class Episode:
    """One episode read back from the buffer.

    ``obs_index`` is episode-relative here (index into this episode's low-dim arrays).
    """

    low_dim: dict[str, np.ndarray]
    images: dict[str, np.ndarray]
    obs_time: np.ndarray
    obs_index: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def n_steps(self) -> int:
        return len(next(iter(self.low_dim.values()))) if self.low_dim else 0

    @property
    def n_images(self) -> int:
        return len(self.obs_index)


def _low_dim_chunks(spec: ArraySpec) -> tuple[int, ...]:
    return (4096, *spec.shape)


def _image_chunks(spec: ArraySpec) -> tuple[int, ...]:
    return (1, *spec.shape)


class ReplayBuffer:
    """Episode store on a zarr directory; create with :meth:`create`, open with :meth:`open`."""

    def __init__(self, root: zarr.Group, path: Path, mode: str, schema: BufferSchema):
        self._root = root
        self.path = path
        self.mode = mode
        self.schema = schema
        self._n = 0
        self._recover()

    # ------------------------------------------------------------------ construction
    @classmethod
    def create(cls, path: str | Path, attrs: dict[str, Any], schema: BufferSchema,
               overwrite: bool = False) -> "ReplayBuffer":
        """Create an empty buffer at ``path``.

        Args:
            path: directory of the zarr store.
            attrs: root attributes (task, robot, camera_names, image_size, low_dim_hz, image_hz, ...);
                must be JSON-serialisable; ``camera_names`` (if given) must equal the schema's cameras.
            schema: arrays to create.
            overwrite: replace an existing store instead of raising.

        Raises:
            ReplayBufferError: the path already holds something (and not ``overwrite``), or bad attrs.
        """
        path = Path(path)
        if path.exists() and any(path.iterdir()) and not overwrite:
            raise ReplayBufferError(f"{path}: already exists; open it with ReplayBuffer.open(path, 'a')")
        bad = [k for k in _MANAGED_ATTRS if k in attrs]
        if bad:
            raise ReplayBufferError(f"{path}: attrs {bad} are managed by the buffer")
        if "camera_names" in attrs and list(attrs["camera_names"]) != list(schema.images):
            raise ReplayBufferError(
                f"{path}: attrs camera_names {list(attrs['camera_names'])} != schema cameras {list(schema.images)}")
        _check_json(attrs, path)
        root = zarr.open_group(str(path), mode="w")
        data = root.create_group("data")
        obs = root.create_group("obs")
        meta = root.create_group("meta")
        for k, s in schema.low_dim.items():
            data.create_array(k, shape=(0, *s.shape), dtype=s.dtype, chunks=_low_dim_chunks(s))
        for k, s in schema.images.items():
            if k in (_OBS_TIME, _OBS_INDEX):
                raise ReplayBufferError(f"{path}: camera name {k!r} is reserved")
            obs.create_array(k, shape=(0, *s.shape), dtype=s.dtype, chunks=_image_chunks(s))
        obs.create_array(_OBS_TIME, shape=(0,), dtype="float64", chunks=(4096,))
        obs.create_array(_OBS_INDEX, shape=(0,), dtype="int64", chunks=(4096,))
        meta.create_array("episode_ends", shape=(0,), dtype="int64", chunks=(4096,))
        meta.create_array("obs_episode_ends", shape=(0,), dtype="int64", chunks=(4096,))
        all_attrs = dict(attrs)
        all_attrs.setdefault("camera_names", list(schema.images))
        root.attrs.update(_jsonable({**all_attrs, "schema": schema.name, "episodes": []}))
        return cls(root, path, "a", schema)

    @classmethod
    def open(cls, path: str | Path, mode: Literal["r", "a"] = "r",
             schema: BufferSchema | None = None) -> "ReplayBuffer":
        """Open an existing buffer.

        Args:
            path: directory of the zarr store.
            mode: ``"r"`` read-only or ``"a"`` append (uncommitted data is truncated on open).
            schema: expected schema; ``None`` accepts any buffer whose ``attrs["schema"]`` is
                :data:`SCHEMA_ID`.

        Raises:
            ReplayBufferError: missing path / not a buffer; SchemaMismatchError: other schema.
        """
        path = Path(path)
        if mode not in ("r", "a"):
            raise ReplayBufferError(f"{path}: mode must be 'r' or 'a', got {mode!r}")
        if not path.exists():
            raise ReplayBufferError(f"{path}: no replay buffer here (path does not exist)")
        try:
            root = zarr.open_group(str(path), mode="r" if mode == "r" else "r+")
        except Exception as exc:  # zarr raises several types for non-stores
            raise ReplayBufferError(f"{path}: not a zarr replay buffer ({exc})") from exc
        found = _schema_on_disk(root, path)
        expected_name = schema.name if schema is not None else SCHEMA_ID
        if found.name != expected_name:
            raise SchemaMismatchError(
                f"{path}: schema {found.name!r}, expected {expected_name!r}")
        if schema is not None:
            diff = schema.diff(found)
            if diff:
                raise SchemaMismatchError(f"{path}: schema mismatch: " + "; ".join(diff))
        return cls(root, path, mode, found)

    @classmethod
    def open_or_create(cls, path: str | Path, attrs: dict[str, Any], schema: BufferSchema) -> "ReplayBuffer":
        """Open ``path`` for appending if it exists (schema and attrs must match), else create it."""
        path = Path(path)
        if path.exists() and any(path.iterdir()):
            rb = cls.open(path, "a", schema)
            for k, v in attrs.items():
                if k in rb.attrs and _jsonable(rb.attrs[k]) != _jsonable(v):
                    raise SchemaMismatchError(
                        f"{path}: attribute {k!r} is {rb.attrs[k]!r} on disk, got {v!r}")
            return rb
        return cls.create(path, attrs, schema)

    # ------------------------------------------------------------------ recovery
    def _recover(self) -> None:
        meta = self._root["meta"]
        ends = np.asarray(meta["episode_ends"][:], dtype=np.int64)
        obs_ends = np.asarray(meta["obs_episode_ends"][:], dtype=np.int64)
        episodes = list(self._root.attrs.get("episodes", []))
        n = len(ends)
        if len(obs_ends) < n or len(episodes) < n:
            raise ReplayBufferError(
                f"{self.path}: corrupt buffer: {n} episode_ends but {len(obs_ends)} obs_episode_ends "
                f"and {len(episodes)} episode records")
        end = int(ends[-1]) if n else 0
        obs_end = int(obs_ends[n - 1]) if n else 0
        for k in self.schema.low_dim:
            if self._root["data"][k].shape[0] < end:
                raise ReplayBufferError(f"{self.path}: corrupt buffer: data/{k} shorter than episode_ends")
        for k in (*self.schema.images, _OBS_TIME, _OBS_INDEX):
            if self._root["obs"][k].shape[0] < obs_end:
                raise ReplayBufferError(f"{self.path}: corrupt buffer: obs/{k} shorter than obs_episode_ends")
        self._ends = ends
        self._obs_ends = obs_ends[:n]
        self._n = n
        if self.mode != "r":
            self._truncate(end, obs_end, n, len(obs_ends), episodes)

    def _truncate(self, end: int, obs_end: int, n: int, n_obs_ends: int, episodes: list) -> None:
        for k in self.schema.low_dim:
            a = self._root["data"][k]
            if a.shape[0] > end:
                a.resize((end, *a.shape[1:]))
        for k in (*self.schema.images, _OBS_TIME, _OBS_INDEX):
            a = self._root["obs"][k]
            if a.shape[0] > obs_end:
                a.resize((obs_end, *a.shape[1:]))
        if n_obs_ends > n:
            self._root["meta"]["obs_episode_ends"].resize((n,))
        if len(episodes) > n:
            self._root.attrs["episodes"] = episodes[:n]

    # ------------------------------------------------------------------ writing
    def append_episode(self, low_dim: dict[str, np.ndarray], images: dict[str, np.ndarray],
                       obs_time: np.ndarray, obs_index: np.ndarray,
                       meta: dict[str, Any] | None = None) -> int:
        """Append one episode atomically and return its index.

        Args:
            low_dim: every schema low-dim array, each (T, ...) with the same T.
            images: every schema camera, each (K, H, W, 3) uint8 with the same K.
            obs_time: (K,) episode-relative image times, s.
            obs_index: (K,) EPISODE-RELATIVE indices into the low-dim arrays (0 <= i < T,
                non-decreasing); stored as global indices.
            meta: JSON-serialisable episode record (seed, success, ...); ``n_steps`` and
                ``n_images`` are filled in.

        Raises:
            ReplayBufferError: read-only buffer, missing/extra arrays, wrong shapes or dtypes.
        """
        record = self._write_payload(low_dim, images, obs_time, obs_index, meta)
        self._commit(record)
        return self._n - 1

    def _write_payload(self, low_dim, images, obs_time, obs_index, meta) -> dict[str, Any]:
        if self.mode == "r":
            raise ReplayBufferError(f"{self.path}: opened read-only")
        low, T = self._check_group("data", low_dim, self.schema.low_dim)
        imgs, K = self._check_group("obs", images, self.schema.images)
        obs_time = np.asarray(obs_time, dtype=np.float64).reshape(-1)
        obs_index = np.asarray(obs_index)
        if not np.issubdtype(obs_index.dtype, np.integer):
            raise ReplayBufferError(f"{self.path}: obs_index must be integers, got {obs_index.dtype}")
        obs_index = obs_index.astype(np.int64).reshape(-1)
        if not imgs:
            K = len(obs_index)
        if len(obs_time) != K or len(obs_index) != K:
            raise ReplayBufferError(
                f"{self.path}: obs_time ({len(obs_time)}) and obs_index ({len(obs_index)}) must have K={K} entries")
        if T == 0:
            raise ReplayBufferError(f"{self.path}: empty episode")
        if K and (obs_index.min() < 0 or obs_index.max() >= T or np.any(np.diff(obs_index) < 0)):
            raise ReplayBufferError(
                f"{self.path}: obs_index must be episode-relative, non-decreasing and in [0, {T})")
        record = dict(meta or {})
        record["n_steps"] = int(T)
        record["n_images"] = int(K)
        _check_json(record, self.path)
        record = _jsonable(record)
        start = int(self._ends[-1]) if self._n else 0
        for k, v in low.items():
            self._root["data"][k].append(v)
        for k, v in imgs.items():
            self._root["obs"][k].append(v)
        self._root["obs"][_OBS_TIME].append(obs_time)
        self._root["obs"][_OBS_INDEX].append(obs_index + start)
        return record

    def _commit(self, record: dict[str, Any]) -> None:
        T, K = record["n_steps"], record["n_images"]
        end = (int(self._ends[-1]) if self._n else 0) + T
        obs_end = (int(self._obs_ends[-1]) if self._n else 0) + K
        episodes = list(self._root.attrs.get("episodes", []))[: self._n]
        self._root.attrs["episodes"] = [*episodes, record]
        self._root["meta"]["obs_episode_ends"].append(np.array([obs_end], dtype=np.int64))
        self._root["meta"]["episode_ends"].append(np.array([end], dtype=np.int64))
        self._ends = np.append(self._ends, end)
        self._obs_ends = np.append(self._obs_ends, obs_end)
        self._n += 1

    def _check_group(self, group: str, arrays: dict[str, np.ndarray],
                     specs: dict[str, ArraySpec]) -> tuple[dict[str, np.ndarray], int]:
        missing = sorted(set(specs) - set(arrays))
        extra = sorted(set(arrays) - set(specs))
        if missing or extra:
            raise ReplayBufferError(f"{self.path}: {group} arrays: missing {missing}, unexpected {extra}")
        out, lengths = {}, set()
        for k, spec in specs.items():
            a = np.asarray(arrays[k])
            if tuple(a.shape[1:]) != spec.shape or a.ndim != len(spec.shape) + 1:
                raise ReplayBufferError(
                    f"{self.path}: {group}/{k}: expected shape (N, {', '.join(map(str, spec.shape))}), got {a.shape}")
            target = np.dtype(spec.dtype)
            if target == np.uint8 and a.dtype != np.uint8:
                raise ReplayBufferError(f"{self.path}: {group}/{k}: expected uint8 images, got {a.dtype}")
            if target.kind == "f" and not np.all(np.isfinite(a)):
                raise ReplayBufferError(f"{self.path}: {group}/{k}: non-finite values")
            out[k] = a.astype(target, copy=False)
            lengths.add(a.shape[0])
        if len(lengths) > 1:
            raise ReplayBufferError(f"{self.path}: {group} arrays have different lengths {sorted(lengths)}")
        return out, (lengths.pop() if lengths else 0)

    # ------------------------------------------------------------------ reading
    @property
    def attrs(self) -> dict[str, Any]:
        """Root attributes (episodes trimmed to the committed ones)."""
        a = dict(self._root.attrs)
        a["episodes"] = list(a.get("episodes", []))[: self._n]
        return a

    @property
    def n_episodes(self) -> int:
        return self._n

    @property
    def episode_ends(self) -> np.ndarray:
        """(E,) cumulative ends into the low-dim arrays."""
        return self._ends.copy()

    @property
    def obs_episode_ends(self) -> np.ndarray:
        """(E,) cumulative ends into the image arrays."""
        return self._obs_ends.copy()

    @property
    def n_steps(self) -> int:
        return int(self._ends[-1]) if self._n else 0

    @property
    def n_images(self) -> int:
        return int(self._obs_ends[-1]) if self._n else 0

    @property
    def camera_names(self) -> list[str]:
        return list(self.schema.images)

    def _range(self, i: int) -> tuple[int, int, int, int]:
        if not -self._n <= i < self._n:
            raise IndexError(f"episode {i} out of range (n_episodes={self._n})")
        i %= self._n
        s = int(self._ends[i - 1]) if i else 0
        os_ = int(self._obs_ends[i - 1]) if i else 0
        return s, int(self._ends[i]), os_, int(self._obs_ends[i])

    def episode_meta(self, i: int) -> dict[str, Any]:
        """The JSON record of episode ``i``."""
        self._range(i)
        return dict(self.attrs["episodes"][i % self._n])

    def get_episode(self, i: int, cameras: list[str] | None = None) -> Episode:
        """Read episode ``i`` (negative indices count from the end); ``cameras`` limits images read."""
        s, e, os_, oe = self._range(i)
        low = {k: np.asarray(self._root["data"][k][s:e]) for k in self.schema.low_dim}
        cams = self.camera_names if cameras is None else cameras
        imgs = {k: np.asarray(self._root["obs"][k][os_:oe]) for k in cams}
        obs_time = np.asarray(self._root["obs"][_OBS_TIME][os_:oe])
        obs_index = np.asarray(self._root["obs"][_OBS_INDEX][os_:oe]) - s
        return Episode(low, imgs, obs_time, obs_index, self.episode_meta(i))

    def read_low_dim(self, name: str) -> np.ndarray:
        """Whole committed low-dim array ``data/<name>`` (T_total, ...)."""
        return np.asarray(self._root["data"][name][: self.n_steps])

    def read_obs(self, name: str) -> np.ndarray:
        """Whole committed image-rate array ``obs/<name>`` (camera, ``obs_time`` or ``obs_index``)."""
        return np.asarray(self._root["obs"][name][: self.n_images])

    def fingerprint(self) -> str:
        """SHA-256 hex digest of episode ends, attrs and array shapes/dtypes of the committed data."""
        h = hashlib.sha256()
        h.update(np.ascontiguousarray(self._ends, dtype=np.int64).tobytes())
        h.update(np.ascontiguousarray(self._obs_ends, dtype=np.int64).tobytes())
        h.update(json.dumps(_jsonable(self.attrs), sort_keys=True).encode())
        h.update(json.dumps(self.schema.to_json(), sort_keys=True).encode())
        return h.hexdigest()

    def __len__(self) -> int:
        return self._n

    def __repr__(self) -> str:
        return (f"ReplayBuffer({str(self.path)!r}, mode={self.mode!r}, episodes={self._n}, "
                f"steps={self.n_steps}, images={self.n_images}, cameras={self.camera_names})")


def _schema_on_disk(root: zarr.Group, path: Path) -> BufferSchema:
    name = root.attrs.get("schema")
    if name is None:
        raise ReplayBufferError(f"{path}: not a replay buffer (no 'schema' attribute)")
    try:
        data, obs, meta = root["data"], root["obs"], root["meta"]
        meta["episode_ends"], meta["obs_episode_ends"], obs[_OBS_TIME], obs[_OBS_INDEX]
    except KeyError as exc:
        raise ReplayBufferError(f"{path}: not a replay buffer (missing {exc})") from exc
    low = {k: ArraySpec(tuple(a.shape[1:]), np.dtype(a.dtype).name) for k, a in data.arrays()}
    imgs = {k: ArraySpec(tuple(a.shape[1:]), np.dtype(a.dtype).name) for k, a in obs.arrays()
            if k not in (_OBS_TIME, _OBS_INDEX)}
    cams = root.attrs.get("camera_names")
    if cams is not None:
        imgs = {k: imgs[k] for k in cams if k in imgs} | {k: v for k, v in imgs.items() if k not in cams}
    low = dict(sorted(low.items()))
    return BufferSchema(low_dim=low, images=imgs, name=str(name))


def _jsonable(v: Any) -> Any:
    return json.loads(json.dumps(v, default=json_default))


def _check_json(d: dict[str, Any], path: Path) -> None:
    try:
        json.dumps(d, default=json_default)
    except (TypeError, ValueError) as exc:
        raise ReplayBufferError(f"{path}: attributes must be JSON-serialisable ({exc})") from exc
