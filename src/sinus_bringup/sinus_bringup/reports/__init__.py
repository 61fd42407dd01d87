"""Figures of recorded runs in the style of the paper, and their index page."""
