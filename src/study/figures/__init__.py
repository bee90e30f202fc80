"""Figures: the panels' plotting helpers and their footers, and the circuit drawings."""
