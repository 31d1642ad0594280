"""The lockstep protocol of the servo graph: the master side (plant, replay drive), the reactive
side (controller, NN), the recorder's side, pairing and run identity (``docs/topics.md``)."""
