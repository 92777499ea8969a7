"""Evaluation on fixed instance sets: scripted policies, Re./Ti./W.R. with intervals, tables."""
