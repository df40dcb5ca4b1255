"""`imuhoi_jax.data`, a name DESIGN section 10 fixes: the schema-1 files of `imuhoi_jax.io.data`
(load_sequence, save_sequence, Sequence, load_manifest, ...), re-exported whole."""

from imuhoi_jax.io.data import *  # noqa: F401,F403
