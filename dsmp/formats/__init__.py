"""File formats: every byte dsmp reads or writes is defined here, next to ``schemas/``."""
