"""The LeafSystems, one per module, each with its config beside it (``*_config.py``) where it has one; the
math they wrap lives in drake_afc.math. Nothing here imports the application layer (tests/test_layering.py)."""
