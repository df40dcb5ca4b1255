"""Converters from real HOI datasets (OMOMO, BEHAVE, IMHD²) into schema-1 sequences (DESIGN 2, 9).

Each dataset module reads the dataset's own files into `common.Motion` records (source frame,
source frame rate); `common.convert_motion` turns a record into a `data.Sequence` (Y-up world,
30 fps, FK-consistent skeleton, synthesised body IMUs, object IMU, contact labels), and
`common.write_dataset` cuts windows after the split and writes the folder plus ``manifest.json``.

    from imuhoi_jax.io.convert import omomo
    omomo.convert(root, out, options)        # what ``imuhoi convert omomo`` runs

See docs/datasets.md for where the data comes from and what each converter assumes.
"""

from imuhoi_jax.io.convert.common import ConvertOptions, LabelConfig, Motion, ObjectPart, SmplParams  # noqa: F401

DATASETS = ("omomo", "behave", "imhd")


def get_converter(name: str):
    """'omomo' | 'behave' | 'imhd' -> the dataset module (with ``convert(root, out, options, ...)``)."""
    if name == "omomo":
        from imuhoi_jax.io.convert import omomo as m
    elif name == "behave":
        from imuhoi_jax.io.convert import behave as m
    elif name in ("imhd", "imhd2"):
        from imuhoi_jax.io.convert import imhd as m
    else:
        raise ValueError(f"unknown dataset {name!r}, expected one of {DATASETS}")
    return m
