"""A random stand-in for Reloc3r, served from a local torch.hub folder as a user's checkpoint is.

It has Reloc3r's interface (two view dicts in, ``{"pose": (B, 4, 4)}`` out) and random weights:
it checks wiring, never accuracy. Each call is counted in ``calls.txt`` beside ``hubconf.py``.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

HUBCONF = '''
from pathlib import Path

import torch

dependencies = ["torch"]
CALLS = Path(__file__).with_name("calls.txt")


class StandIn(torch.nn.Module):
    """Random weights with Reloc3r's interface: two view dicts in, {"pose": (B, 4, 4)} out."""

    def __init__(self):
        super().__init__()
        torch.manual_seed(0)
        self.encoder = torch.nn.Sequential(torch.nn.Conv2d(3, 4, 5, stride=4), torch.nn.AdaptiveAvgPool2d(1))
        self.head = torch.nn.Linear(8, 2)

    def forward(self, view1, view2):
        with CALLS.open("a") as calls:
            calls.write("call\\n")
        code = torch.cat([self.encoder(view1["img"]).flatten(1), self.encoder(view2["img"]).flatten(1)], 1)
        yaw, forward = self.head(code).unbind(1)
        yaw = 0.1 * torch.tanh(yaw)
        pose = torch.eye(4).repeat(code.shape[0], 1, 1)
        cos, sin = yaw.cos(), yaw.sin()
        pose[:, 0, 0], pose[:, 0, 2], pose[:, 2, 0], pose[:, 2, 2] = cos, sin, -sin, cos
        pose[:, 2, 3] = 1.0 + 0.1 * forward.abs()
        return {"pose": pose}


def reloc3r_relpose():
    return StandIn()
'''


def write_stand_in_hub(folder: Path) -> Path:
    folder.mkdir(parents=True)
    (folder / "hubconf.py").write_text(textwrap.dedent(HUBCONF))
    return folder
