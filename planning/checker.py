# TEMPORARY re-export for the merge; the lead deletes this file.
from .collision import FastChecker  # noqa: F401
