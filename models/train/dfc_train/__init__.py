"""Training, reference solver and ONNX export for dfc's learned DFC back end.

A development dependency only: the shipped `dfc` binary never imports this. See
`models/train/README.md` for the data format and the commands, and
`ARCHITECTURE.md` (section "The learned DFC network") for the choices and their measured costs.
"""

__all__ = ["data", "network", "dfm", "loss", "train", "export"]
