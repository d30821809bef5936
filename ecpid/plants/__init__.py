"""Plants: the MJCF models in their adapters (``ackermann``, ``pan_tilt``), the paper's
ideal equations (``ideal``), and the ``registry`` that builds either by model name."""
