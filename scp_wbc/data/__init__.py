"""Demonstration storage: the zarr replay buffer and a synthetic-dataset generator."""

from scp_wbc.data.replay_buffer import (
    SCHEMA_ID,
    ArraySpec,
    BufferSchema,
    Episode,
    ReplayBuffer,
    ReplayBufferError,
    SchemaMismatchError,
    demos_schema,
)

__all__ = [
    "SCHEMA_ID",
    "ArraySpec",
    "BufferSchema",
    "Episode",
    "ReplayBuffer",
    "ReplayBufferError",
    "SchemaMismatchError",
    "demos_schema",
]
