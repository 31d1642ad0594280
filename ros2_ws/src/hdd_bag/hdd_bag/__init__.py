"""Recording, bag format and replay of the HDD servo graph (see ``docs/recording.md``)."""
