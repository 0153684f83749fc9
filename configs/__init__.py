"""The project's YAML configs, installed as the package ``risk_aware_configs`` (package data),
so that the default scene and curves are found outside the checkout too: ``pip install .``
puts them in site-packages, and ``envs.config.packaged_config(name)`` reads them there
(:mod:`importlib.resources`). In the checkout the same files are edited here."""
