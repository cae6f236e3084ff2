"""EfficientNet-Lite0's architecture constants, shared by its describer and its network.

Apart from both so that :mod:`vprbench.describe.efficientnet` (no torch at import) and
:mod:`vprbench.describe.efficientnet_net` (the torch network, imported only to build one)
read them without importing each other.
"""

ARCH = "efficientnet-lite0"
NUM_BLOCKS = 16
