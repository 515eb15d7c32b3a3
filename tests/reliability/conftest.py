"""What the reliability tests share: a pickle payload whose execution leaves a mark."""
from pathlib import Path

import pytest


class _Payload:
    """Unpickling this touches ``marker``: the proof that a load executed code from the file."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (Path.touch, (Path(self.marker),))


@pytest.fixture
def payload():
    """``payload(marker)``: an object whose unpickling creates the file ``marker``."""
    return _Payload
