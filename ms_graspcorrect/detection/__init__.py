"""Stage 1: VLM-guided grasp detection (paper section 3.1)."""
