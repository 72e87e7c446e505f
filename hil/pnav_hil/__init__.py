"""The virtual hardware-in-the-loop rig: the real firmware in simavr, scenarios, fault injection."""
