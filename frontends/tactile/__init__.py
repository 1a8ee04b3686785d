"""Tactile alignment: a reconstructed touch (depth, normals, mask) against the mesh, to ``gel_T_obj``
with a rank-aware information matrix. ``align`` is vtloc's Gauss-Newton form with candidate search
(``candidates``) and the observed subspace (``info``); ``paper`` is the paper's pyramid gradient descent.

May import ``frontends.core`` and ``frontends.gelsight``.
"""
