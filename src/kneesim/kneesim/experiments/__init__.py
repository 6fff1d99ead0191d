"""The seed's experiments and the project's own, their reports, provenance and the backends
that run their trials."""
