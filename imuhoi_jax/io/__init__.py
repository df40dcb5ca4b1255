"""Files in and out: BVH files and rigs, vendor sensor exports and calibration, dataset
converters, schema-1 sequences, checkpoints and shipped weights, exports, the live stream.
"""
