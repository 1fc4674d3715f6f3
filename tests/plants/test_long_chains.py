"""Long serial chains: the normalised URDFs of big plants load as the same model in every engine.

PyBullet reads a URDF in pieces of 8 KB and breaks numbers at the seams, so a normalised URDF written as one
line (as it once was) loaded 30- and 40-joint chains not at all and a 60-joint chain with a wrong axis. The
normalised files are now written one element per line (``plants.urdf.PYBULLET_MAX_LINE``).
"""

from __future__ import annotations

import numpy as np
import pytest

from harness.checks.audit import audit
from plants import Plant
from plants.urdf import PYBULLET_MAX_LINE

CHAIN_LENGTHS = (10, 22, 30, 40, 60)


def serial_chain_urdf(n: int) -> str:
    """An n-joint serial chain with skew unit axes, rotated joint frames and full, rotated inertia tensors.

    Seeded by n; masses fall from 1 kg to about 0.25 kg along the chain, links are 0.5 m long.
    """
    rng = np.random.default_rng(n)
    parts = [f'<?xml version="1.0"?>\n<robot name="chain{n}">\n  <link name="base"/>\n']
    for i in range(1, n + 1):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        rpy = rng.uniform(-0.5, 0.5, 3)
        parent = "base" if i == 1 else f"link{i - 1}"
        parts.append(
            f'  <joint name="joint{i}" type="revolute">\n'
            f'    <origin xyz="0.01 -0.02 -0.5" rpy="{rpy[0]:.4f} {rpy[1]:.4f} {rpy[2]:.4f}"/>\n'
            f'    <parent link="{parent}"/>\n    <child link="link{i}"/>\n'
            f'    <axis xyz="{axis[0]:.4f} {axis[1]:.4f} {axis[2]:.4f}"/>\n'
            '    <limit lower="-3" upper="3" effort="50" velocity="20"/>\n  </joint>\n'
        )
        mass = 1.0 / (1.0 + 0.05 * i)
        parts.append(
            f'  <link name="link{i}">\n    <inertial>\n      <origin xyz="0.01 0.015 -0.25" rpy="0.3 -0.2 0.5"/>\n'
            f'      <mass value="{mass:.4f}"/>\n'
            f'      <inertia ixx="{0.021 * mass:.5f}" ixy="{0.001 * mass:.5f}" ixz="{-0.0015 * mass:.5f}" '
            f'iyy="{0.023 * mass:.5f}" iyz="{0.0008 * mass:.5f}" izz="{0.004 * mass:.5f}"/>\n'
            "    </inertial>\n  </link>\n"
        )
    parts.append("</robot>\n")
    return "".join(parts)


@pytest.fixture(scope="module")
def chains(tmp_path_factory) -> dict[int, Plant]:
    folder = tmp_path_factory.mktemp("chains")
    out = {}
    for n in CHAIN_LENGTHS:
        path = folder / f"chain{n}.urdf"
        path.write_text(serial_chain_urdf(n))
        out[n] = Plant.from_urdf(path, name=f"chain{n}")
    return out


def test_normalised_files_have_short_lines(chains):
    for plant in chains.values():
        for path in (plant.prepared.engine_path, plant.prepared.reference_path):
            lines = path.read_text().splitlines()
            assert len(lines) > 4 * plant.n  # one element per line, not one long line
            assert max(len(line.encode()) for line in lines) < PYBULLET_MAX_LINE
    # the 60-joint engine URDF is several times PyBullet's read buffer: the seam case is really exercised
    assert chains[60].prepared.engine_path.stat().st_size > 4 * (PYBULLET_MAX_LINE + 1)


@pytest.mark.engines
@pytest.mark.parametrize("n", CHAIN_LENGTHS)
def test_long_chain_audit(chains, n, engine_name, tol):
    result = audit(chains[n], engine_name, samples=20, seed=0)
    assert result.mass_rel_err <= tol.AUDIT_MASS_REL, result
    assert result.bias_rel_err <= tol.AUDIT_BIAS_REL, result
    assert result.qdd_rel_err <= tol.AUDIT_QDD_REL, result
