"""MultibodyPlant builders: capsules, arms, continuum robots, anatomies."""
