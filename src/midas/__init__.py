"""midas: multimodal-prompt manipulation policies (MIDAS, ICML 2024) and a VIMA-compatible benchmark."""

__version__ = "0.1.0"
