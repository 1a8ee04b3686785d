"""Edge-based object pose: image or depth edges against the rendered mesh. ``images`` makes the
observed edges, ``model`` the mesh's 3-D edge samples, ``coarse`` the initial guess; ``paper`` is the
paper's sparse cost then directional chamfer; ``improved`` (with ``fit``, ``tensor``, ``projection``,
``settings``) is Levenberg-Marquardt on an orientation-binned distance tensor with analytic Jacobians.

May import ``frontends.core``.
"""
