"""Plant model, sampled-data simulator and the plant_sim node of the adaptive delayed resonator."""
