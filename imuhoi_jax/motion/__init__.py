"""Where motion comes from: BVH retargeting, rest poses and jump cuts, the real-motion library,
the synthetic generator, the objects and the HOI composer, the IMUs synthesised on it, datasets.
"""
