"""Root pytest setup (tests/conftest.py holds the fixtures): the ``wmr`` command's
persistent compilation cache is on by default in the user's cache directory
(wmr_jax.xla.compile_cache_setting); tests must not write there, so unless the caller
chose a cache (WMR_COMPILE_CACHE=DIR), it is off for the test session and every ``wmr``
process the tests start."""

import os

if not os.environ.get("WMR_COMPILE_CACHE", "").strip():
    os.environ["WMR_COMPILE_CACHE"] = "off"
