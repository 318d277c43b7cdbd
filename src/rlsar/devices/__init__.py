"""The hardware path (thesis §4.1): the grbl track, the readers, the edge link and rig checks."""
