"""The thesis evaluation in simulation (chapters 5 and 6): episodes, rounds, reports, figures."""
