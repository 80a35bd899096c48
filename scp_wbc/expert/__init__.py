"""Scripted operator that plays the human teleoperator: stroke planning, references, episodes."""
