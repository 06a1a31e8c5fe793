"""Synthetic stereo scenes with ground truth (entry point: ``scene.make_scene``).

Motions (``motion.load_motion``): BVH files (``bvh``) mapped by skeleton family (``families``)
onto key points (``keypoints``) in a stage frame (``retarget``), measured (``measure``) and
fitted by batched IK (``ik``), or procedural motions (``procedural``). The independent ray-cast
renderer: geometry (``raycast``), its own body (``avatar``), backdrop and renderer (``render``).
Scenes: settings and rig (``scene_config``), textures (``textures``), the built scene
(``scene_build``) and the folder writer (``scene``). ``chessboard``: calibration board images.
"""
