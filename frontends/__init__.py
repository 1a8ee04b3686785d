"""The frontends: everything from images and geometry to typed measurements, with no GTSAM.

``core`` is the foundation every layer imports (errors, poses, records, measurement types, the rig,
strict config loading, headless rendering). ``objects`` loads the known meshes (procedural objects,
YCB scans, user files). ``poe``, ``edges`` and ``gelsight`` are the three sensing frontends, each in
the paper's form and vtloc's improved one; ``tactile`` aligns a reconstructed touch to the mesh.
May import: numpy, SciPy, OpenCV, trimesh, pyrender. Never ``gtsam``, ``factors``, ``fusion`` or ``sim``.
"""
