"""meshcat, imported once with its import-time DeprecationWarning silenced.

meshcat 0.3.2 imports ``zmq.eventloop.ioloop``, which pyzmq >= 17 deprecates with a warning
at import; that is meshcat's business, not an error of ours (tests turn warnings into errors).
"""

import warnings

with warnings.catch_warnings():
    warnings.filterwarnings(
        "ignore", message=r"zmq\.eventloop\.ioloop is deprecated", category=DeprecationWarning
    )
    import meshcat
    import meshcat.animation as animation
    import meshcat.geometry as geometry

__all__ = ["animation", "geometry", "meshcat"]
