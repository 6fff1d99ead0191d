"""kneesim."""
