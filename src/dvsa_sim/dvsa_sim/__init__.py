"""dvsa_sim: the emulated discrete variable stiffness actuator (plant, clutch manager)."""
