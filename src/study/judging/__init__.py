"""Judging: the verdicts of the paper's claims (thresholds as data, statistics) and the claims table."""
