"""Spinning-LiDAR models: beam geometry, firing timing, range limits and noise, and for the Velodyne sensors
lopf decodes, the data-packet layout.

Numbers are the manufacturers' (Velodyne VLP-16, Puck Hi-Res, VLP-32C, HDL-32E and HDL-64E S2 manuals, the
Ouster OS1-64 datasheet): laser elevations and azimuth offsets indexed by laser id (the order inside a data
block), the firing timing that places each return in time and azimuth, and the accuracy that sets the
simulator's range noise (σ = half the stated typical accuracy).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lopf.errors import ConfigError


@dataclass(frozen=True)
class Sensor:
    name: str
    elevations_deg: tuple[float, ...]  # by laser id
    azimuth_offsets_deg: tuple[float, ...]  # by laser id, added to the block azimuth
    vertical_offsets_m: tuple[float, ...]  # by laser id, height of the laser's origin above the sensor's
    distance_resolution_m: float
    lasers_per_firing: int  # lasers in one firing sequence
    firings_per_block: int  # firing sequences in one 32-channel data block
    laser_spacing_us: float  # time between consecutive laser slots of one firing
    lasers_per_step: int  # lasers that fire together (the VLP-32C fires in pairs)
    firing_cycle_us: float  # time of one firing sequence, including recharge
    product_id: int | None  # factory byte 1205 of a data packet; None: lopf does not decode its packets
    max_range_m: float
    min_range_m: float = 0.4
    range_noise_m: float = 0.015  # σ of the range error
    dropout: float = 0.01  # fraction of returns lost at random
    columns_per_rotation: int | None = None  # fixed azimuth columns (Ouster); None: from firing_cycle_us

    @property
    def decodes_packets(self) -> bool:
        return self.product_id is not None

    @property
    def n_rings(self) -> int:
        return len(self.elevations_deg)

    @property
    def block_duration_us(self) -> float:
        return self.firing_cycle_us * self.firings_per_block

    def ring_of_laser(self) -> np.ndarray:
        """Ring number per laser id: rings count up from the lowest beam, as the ROS driver numbers them."""
        order = np.argsort(np.asarray(self.elevations_deg), kind="stable")
        rings = np.empty(len(order), dtype=np.uint16)
        rings[order] = np.arange(len(order), dtype=np.uint16)
        return rings

    def firing_period_us(self, rate_hz: float) -> float:
        """Time between consecutive firing sequences (azimuth columns) at a spin rate."""
        if self.columns_per_rotation:
            return 1e6 / (rate_hz * self.columns_per_rotation)
        return self.firing_cycle_us

    def laser_offsets_us(self) -> np.ndarray:
        """(lasers_per_firing,) firing time of each laser within its firing sequence."""
        laser = np.arange(self.lasers_per_firing)
        return (laser // self.lasers_per_step) * self.laser_spacing_us

    def slot_offsets_us(self) -> np.ndarray:
        """(32,) firing time of each channel slot of a data block, from the block's first firing."""
        slot = np.arange(32)
        laser, firing = slot % self.lasers_per_firing, slot // self.lasers_per_firing
        return firing * self.firing_cycle_us + (laser // self.lasers_per_step) * self.laser_spacing_us


# fmt: off
VLP16 = Sensor(
    name="vlp16",
    elevations_deg=(-15.0, 1.0, -13.0, 3.0, -11.0, 5.0, -9.0, 7.0, -7.0, 9.0, -5.0, 11.0, -3.0, 13.0, -1.0, 15.0),
    azimuth_offsets_deg=(0.0,) * 16,
    vertical_offsets_m=(0.0112, -0.0007, 0.0097, -0.0022, 0.0081, -0.0037, 0.0066, -0.0051, 0.0051, -0.0066,
                        0.0037, -0.0081, 0.0022, -0.0097, 0.0007, -0.0112),
    distance_resolution_m=0.002, lasers_per_firing=16, firings_per_block=2, laser_spacing_us=2.304,
    lasers_per_step=1, firing_cycle_us=55.296, product_id=0x22, max_range_m=100.0,
)

PUCK_HIRES = Sensor(
    name="puck-hires",
    elevations_deg=(-10.0, 0.667, -8.667, 2.0, -7.333, 3.333, -6.0, 4.667, -4.667, 6.0, -3.333, 7.333, -2.0,
                    8.667, -0.667, 10.0),
    azimuth_offsets_deg=(0.0,) * 16,
    vertical_offsets_m=(0.0074, -0.0009, 0.0065, -0.0018, 0.0055, -0.0027, 0.0046, -0.0037, 0.0037, -0.0046,
                        0.0027, -0.0055, 0.0018, -0.0065, 0.0009, -0.0074),
    distance_resolution_m=0.002, lasers_per_firing=16, firings_per_block=2, laser_spacing_us=2.304,
    lasers_per_step=1, firing_cycle_us=55.296, product_id=0x24, max_range_m=100.0,
)

HDL32E = Sensor(
    name="hdl32e",
    elevations_deg=(-30.67, -9.33, -29.33, -8.0, -28.0, -6.67, -26.67, -5.33, -25.33, -4.0, -24.0, -2.67, -22.67,
                    -1.33, -21.33, 0.0, -20.0, 1.33, -18.67, 2.67, -17.33, 4.0, -16.0, 5.33, -14.67, 6.67, -13.33,
                    8.0, -12.0, 9.33, -10.67, 10.67),
    azimuth_offsets_deg=(0.0,) * 32,
    vertical_offsets_m=(0.0,) * 32,
    distance_resolution_m=0.002, lasers_per_firing=32, firings_per_block=1, laser_spacing_us=1.152,
    lasers_per_step=1, firing_cycle_us=46.08, product_id=0x21, max_range_m=100.0, range_noise_m=0.01,
)

VLP32C = Sensor(
    name="vlp32c",
    elevations_deg=(-25.0, -1.0, -1.667, -15.639, -11.31, 0.0, -0.667, -8.843, -7.254, 0.333, -0.333, -6.148,
                    -5.333, 1.333, 0.667, -4.0, -4.667, 1.667, 1.0, -3.667, -3.333, 3.333, 2.333, -2.667, -3.0,
                    7.0, 4.667, -2.333, -2.0, 15.0, 10.333, -1.333),
    azimuth_offsets_deg=(1.4, -4.2, 1.4, -1.4, 1.4, -1.4, 4.2, -1.4, 1.4, -4.2, 1.4, -1.4, 4.2, -1.4, 4.2, -1.4,
                         1.4, -4.2, 1.4, -4.2, 4.2, -1.4, 1.4, -1.4, 1.4, -1.4, 1.4, -4.2, 4.2, -1.4, 1.4, -1.4),
    vertical_offsets_m=(0.0,) * 32,
    distance_resolution_m=0.004, lasers_per_firing=32, firings_per_block=1, laser_spacing_us=2.304,
    lasers_per_step=2, firing_cycle_us=55.296, product_id=0x28, max_range_m=200.0,
)

# Simulated only (lopf reads their point clouds, not their packets).
HDL64E = Sensor(
    name="hdl64e",
    elevations_deg=tuple(np.round(np.concatenate([np.linspace(2.0, -8.33, 32), np.linspace(-8.83, -24.33, 32)]),
                                  3).tolist()),
    azimuth_offsets_deg=(0.0,) * 64,
    vertical_offsets_m=(0.0,) * 64,
    distance_resolution_m=0.002, lasers_per_firing=64, firings_per_block=1, laser_spacing_us=1.5,
    lasers_per_step=2, firing_cycle_us=48.0, product_id=None, max_range_m=120.0, min_range_m=0.9,
    range_noise_m=0.01,
)

OS1_64 = Sensor(
    name="os1-64",
    elevations_deg=tuple(np.round(np.linspace(16.6, -16.6, 64), 3).tolist()),
    azimuth_offsets_deg=(0.0,) * 64,
    vertical_offsets_m=(0.0,) * 64,
    distance_resolution_m=0.001, lasers_per_firing=64, firings_per_block=1, laser_spacing_us=0.0,
    lasers_per_step=1, firing_cycle_us=97.656, product_id=None, max_range_m=120.0, min_range_m=0.3,
    range_noise_m=0.015, columns_per_rotation=1024,
)
# fmt: on

SENSORS = {s.name: s for s in (VLP16, PUCK_HIRES, VLP32C, HDL32E, HDL64E, OS1_64)}
PACKET_SENSORS = {name: s for name, s in SENSORS.items() if s.decodes_packets}
PRODUCT_NAMES = {
    0x21: "HDL-32E",
    0x22: "VLP-16",
    0x24: "Puck Hi-Res",
    0x28: "VLP-32C",
    0x31: "Velarray",
    0x40: "VLS-128",
}


def get_sensor(name: str, packets: bool = False) -> Sensor:
    """A sensor by name; with `packets`, only those whose data packets lopf decodes."""
    known = PACKET_SENSORS if packets else SENSORS
    try:
        return known[name.lower()]
    except KeyError:
        raise ConfigError(f"unknown sensor {name!r}; known: {', '.join(known)}") from None
