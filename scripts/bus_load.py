#!/usr/bin/env python3
"""Bus load of the NCDS CAN protocol at a given loop rate: frames/s and the
share of a 1 Mbit/s classic bus and of a CAN FD bus (1 Mbit/s arbitration,
5 Mbit/s data phase), with worst-case bit stuffing. Mirrors the layout rules
of ncds-embedded/src/can/vector.rs (tested there: D=2,3,7,8,44).
Usage: scripts/bus_load.py [RATE_HZ]  -> a Markdown table."""

import argparse

HEADER, FD_MAX_PER_FRAME = 2, 15
FD_LENGTHS = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64]
STATUS_FRAMES_PER_S = 6 * 10  # 6 pages at 10 Hz, 8 data bytes each


def layout(dim, fd):
    if not fd:
        return dim, HEADER + 4
    parts = -(-dim // FD_MAX_PER_FRAME)
    per = -(-dim // parts)
    return parts, next(l for l in FD_LENGTHS if l >= HEADER + 4 * per)


def classic_bits(n):
    """11-bit id data frame: 47 + 8n bits, plus worst-case stuffing over the
    34 + 8n stuffable bits (SOF..CRC)."""
    return 47 + 8 * n + (34 + 8 * n - 1) // 4


def fd_time_us(n, nominal=1.0, data=5.0):
    """CAN FD with bit-rate switch: arbitration and ACK/EOF/IFS at `nominal`
    Mbit/s, control, data, stuff count and CRC at `data` Mbit/s."""
    crc = 17 if n <= 16 else 21
    fixed_stuff = 6 if n <= 16 else 7
    nominal_bits = 17 + 16 // 4 + 13  # SOF..BRS with stuffing, CRC delim..IFS
    data_bits = 5 + 8 * n + 4 + crc + fixed_stuff + (5 + 8 * n) // 4
    return nominal_bits / nominal + data_bits / data


def row(dim, rate):
    parts, n = layout(dim, fd=False)
    c_frames = 2 * parts * rate + STATUS_FRAMES_PER_S
    c_load = (2 * parts * rate * classic_bits(n) + STATUS_FRAMES_PER_S * classic_bits(8)) / 1e6
    fparts, fn = layout(dim, fd=True)
    f_frames = 2 * fparts * rate + STATUS_FRAMES_PER_S
    f_load = (2 * fparts * rate * fd_time_us(fn) + STATUS_FRAMES_PER_S * classic_bits(8)) / 1e6
    return (
        f"| {dim} | {2 * parts} × {n} B | {c_frames:,} | {100 * c_load:.1f} % | "
        f"{2 * fparts} × {fn} B | {f_frames:,} | {100 * f_load:.1f} % |"
    )


def rate_hz(text):
    """A loop rate firmware-sim accepts (`--rate-hz`: 1 to 10 000 Hz)."""
    rate = int(text)
    if not 1 <= rate <= 10_000:
        raise argparse.ArgumentTypeError(f"{text}: firmware-sim --rate-hz takes 1 to 10000 Hz")
    return rate


def main():
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("Usage:")[0].split()))
    ap.add_argument("rate", nargs="?", type=rate_hz, default=1000, metavar="RATE_HZ",
                    help="the controller's loop rate, one answer per period (default 1000)")
    rate = ap.parse_args().rate
    print(f"Loop rate {rate} Hz; STATUS adds {STATUS_FRAMES_PER_S} classic frames/s. Worst-case bit stuffing.\n")
    print("| D | classic frames per step | classic frames/s | 1 Mbit/s classic load | FD frames per step | FD frames/s | FD load (1 / 5 Mbit/s) |")
    print("|---|---|---|---|---|---|---|")
    for dim in (2, 3, 7, 8, 44):
        print(row(dim, rate))


if __name__ == "__main__":
    main()
