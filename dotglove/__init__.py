"""dotglove: full 3D hand pose from a stereo camera pair and a dotted glove."""

__version__ = "0.1.0"
