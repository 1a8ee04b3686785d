"""The point of expansion (POE): where the camera is heading, from dense optical flow between two
frames. ``paper`` is the paper's Algorithm 1; ``improved`` removes the rotational flow first and
intersects the flow lines robustly; ``windows`` averages POEs over windows of hand travel;
``servo_correction`` turns a POE-to-goal pixel error into a task-space correction.

May import ``frontends.core``.
"""
