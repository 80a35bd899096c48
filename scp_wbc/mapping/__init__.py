"""Similarity mapping of policy intents onto the encoded surface (Section III-A)."""

from scp_wbc.mapping.similarity import MappingConfig, MappingError, MappingResult, SimilarityMapper

__all__ = ["MappingConfig", "MappingError", "MappingResult", "SimilarityMapper"]
