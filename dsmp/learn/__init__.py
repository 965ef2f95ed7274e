"""Learning: Gaussian mixture models (Eq. 4-6) and their regression (Eq. 7)."""
