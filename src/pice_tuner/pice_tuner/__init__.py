"""pice_tuner."""
