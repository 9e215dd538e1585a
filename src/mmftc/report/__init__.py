"""Figures and tables, made from trajectory records only."""
