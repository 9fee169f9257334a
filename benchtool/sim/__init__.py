"""The offline simulator: single and batched runs, the thesis scenarios."""
