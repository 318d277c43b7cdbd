"""The SAR pipeline (thesis §3.2): preprocessing, holograms, refinement and confidence."""
