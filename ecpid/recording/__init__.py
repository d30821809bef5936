"""Rerun recordings of runs: entity ``paths``, the ``recorder``, the 3D ``scene``, the head
``camera``, the default ``blueprint``, and opening a recording (``viewer``)."""
