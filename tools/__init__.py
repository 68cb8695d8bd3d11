"""Tools: replay, figures and helper scripts."""
