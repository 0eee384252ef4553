"""Pair generation and GCBC training (see the action-generation issue)."""
