"""Optimisation and studies on top of wmr_jax (which never imports this package)."""
