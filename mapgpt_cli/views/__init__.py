"""Views of the panoramas: which ones an agent is shown (select) and their captions (caption)."""
