"""torchmocap: markerless stereo 3D human motion capture with a batched particle filter.

A reimplementation of Azad, Ude, Asfour, Cheng and Dillmann, "Image-Based Markerless 3d Human
Motion Capture using Multiple Cues". All particles are one tensor ``q[N, D]``; see DESIGN.md.
"""

__version__ = "0.1.0"
