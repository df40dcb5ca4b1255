"""The shipped weights as package data (``imuhoi_jax._weights``).

This folder stays at the top of the repository; ``pyproject.toml`` maps the package
``imuhoi_jax._weights`` onto it (``tool.setuptools.package-dir``), so that a wheel carries every
``<name>/`` folder here and ``imuhoi_jax.io.shipped`` finds them with ``importlib.resources`` after
``pip install`` (and in an editable install, here). Each folder: ``config.json``, ``params/``
(orbax), ``params.sha256.json``, ``metrics.json``, ``LICENSE`` and ``CREDITS.md`` (its training
data). Nothing to import.
"""
