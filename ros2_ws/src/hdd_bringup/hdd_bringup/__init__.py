"""Process orchestration of the HDD servo graph (see ``docs/design.md``)."""
