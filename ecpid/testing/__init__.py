"""Checks in pytest: the plugin that turns scenario files' ``[expect]`` bounds into test
items (``plugin``, loaded at every pytest start, light) and the items themselves
(``scenarios``, which run the physics)."""
