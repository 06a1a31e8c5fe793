"""Synthetic stereo scenes with ground truth: BVH motion, retargeting, procedural motions, the
independent ray-cast renderer and the scene writer (``scene.make_scene``)."""
