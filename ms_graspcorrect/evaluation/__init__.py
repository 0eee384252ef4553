"""Evaluations, one module per stage: ``expert`` (the experts' success), ``detection`` (contact
errors), ``goal`` (goal images against the real ones) and ``correction`` (with/without the hook)."""
