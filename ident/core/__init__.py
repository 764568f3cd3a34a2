"""Utilities below the model: runtime settings, atomic writes, chunking, 3x3 algebra, JSON files.

Imports nothing else of hipsim.
"""

