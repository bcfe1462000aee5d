"""ocu-sim: an Operator Control Unit simulator for variable-autonomy HRI research.

The core (``arena``, ``sim``, ``nav``, ``switching``, ``trial``, ``operators``) is plain,
deterministic Python with no web imports; ``api`` and ``web/`` are thin layers on top.
"""

__version__ = "0.1.0"
