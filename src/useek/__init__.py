"""useek: unsupervised SE(3)-equivariant 3D keypoints for one-shot manipulation."""

__version__ = "0.1.0"
