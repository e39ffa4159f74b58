"""The detector network of the paper (Fig. 4): a dense branch on [f1, f2, f3, f4] and a U-shaped 3D branch on
f5, concatenated into a dense layer and a softmax over [person, not person]. Layer sizes follow the authors'
released weights (262,599 parameters with 3 × 3 × 3 kernels throughout, as their count of about 265k implies).
The grid is a parameter (its sides must be multiples of 4: two 2× poolings)."""

from __future__ import annotations

import torch
from torch import nn


class UNet3D(nn.Module):
    """1 × X × Y × Z -> conv 4 -> pool -> conv 32 -> pool -> conv 32 -> up 16 (+ skip) -> up 4 (+ skip) ->
    conv 16 -> conv 1 (sigmoid) -> flatten -> dense 512."""

    def __init__(self, grid: tuple[int, int, int], width: int = 512):
        super().__init__()
        if any(g % 4 for g in grid):
            raise ValueError(f"voxel grid {grid}: every side must be a multiple of 4")
        self.c1 = nn.Conv3d(1, 4, 3, padding=1)
        self.c2 = nn.Conv3d(4, 32, 3, padding=1)
        self.c3 = nn.Conv3d(32, 32, 3, padding=1)
        self.pool = nn.MaxPool3d(2)
        self.u1 = nn.ConvTranspose3d(32, 16, 3, stride=2, padding=1, output_padding=1)
        self.u2 = nn.ConvTranspose3d(16 + 32, 4, 3, stride=2, padding=1, output_padding=1)
        self.c4 = nn.Conv3d(4 + 4, 16, 3, padding=1)
        self.c5 = nn.Conv3d(16, 1, 3, padding=1)
        self.dense = nn.Linear(grid[0] * grid[1] * grid[2], width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        a = torch.relu(self.c1(x))
        b = torch.relu(self.c2(self.pool(a)))
        c = torch.relu(self.c3(self.pool(b)))
        u = torch.relu(self.u1(c))
        u = torch.relu(self.u2(torch.cat([u, b], 1)))
        u = torch.relu(self.c4(torch.cat([u, a], 1)))
        u = torch.sigmoid(self.c5(u))
        return torch.relu(self.dense(u.flatten(1)))


class LoPFNet(nn.Module):
    """Logits over [person, not person] from (x2d (B, 145), x3d (B, 1, X, Y, Z)). `use_2d` / `use_3d` switch
    branches off for the paper's ablation (Table IV)."""

    def __init__(
        self,
        grid: tuple[int, int, int] = (8, 8, 4),
        n_2d: int = 145,
        width: int = 512,
        use_2d: bool = True,
        use_3d: bool = True,
    ):
        super().__init__()
        if not (use_2d or use_3d):
            raise ValueError("the network needs at least one branch")
        self.use_2d, self.use_3d = use_2d, use_3d
        self.branch_2d = nn.Sequential(nn.Linear(n_2d, width), nn.ReLU()) if use_2d else None
        self.branch_3d = UNet3D(tuple(grid), width) if use_3d else None
        self.head = nn.Linear(width * (int(use_2d) + int(use_3d)), 2)

    def forward(self, x2d: torch.Tensor, x3d: torch.Tensor) -> torch.Tensor:
        parts = []
        if self.branch_2d is not None:
            parts.append(self.branch_2d(x2d))
        if self.branch_3d is not None:
            parts.append(self.branch_3d(x3d))
        return self.head(torch.cat(parts, 1))
