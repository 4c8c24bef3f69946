"""The shipped data files: scenarios/, lessons/, textures/ (installed as the package ``dvs_core.assets``)."""
