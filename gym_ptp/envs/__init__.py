"""Environment implementations; import ids through ``gym.make("ptp/...")``."""
