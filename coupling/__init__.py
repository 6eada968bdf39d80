"""Coupling prediction and planning (PP-DMPC); the controller registry and the command line."""
