"""The paper's laws, pure numpy: may import numpy and the bottom layer's types, no I/O, no clock."""
