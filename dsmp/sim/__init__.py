"""Closed-loop simulation for ``dsmp reproduce``: perturbation scenarios (:mod:`.scenario`)."""
