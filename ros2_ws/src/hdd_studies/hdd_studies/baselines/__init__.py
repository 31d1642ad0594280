"""The RBF add-on against baselines of the same low-frequency gain (docs/baselines.md)."""
