#!/usr/bin/env python3
# Writes the zip-bomb case of tests/cli/test_cli.cpp (HonestZipBombIsRefusedUnderAMemoryLimit).
import struct, sys, zipfile
# An honest deflate member: 1.6 GB of float64 zeros in a few MB (a zip bomb's ratio, a valid archive).
n = 200_000_000
hdr = "{'descr': '<f8', 'fortran_order': False, 'shape': (%d,), }" % n
hdr += ' ' * ((64 - (10 + len(hdr) + 1) % 64) % 64) + '\n'
with zipfile.ZipFile(sys.argv[1], 'w', compression=zipfile.ZIP_DEFLATED, compresslevel=9) as z:
    with z.open('lat_deg.npy', 'w', force_zip64=True) as f:
        f.write(b'\x93NUMPY\x01\x00' + struct.pack('<H', len(hdr)) + hdr.encode())
        chunk = bytes(1 << 24)
        for _ in range(n * 8 // len(chunk)):
            f.write(chunk)
        f.write(bytes(n * 8 % len(chunk)))
    small = "{'descr': '<f8', 'fortran_order': False, 'shape': (1,), }"
    small += ' ' * ((64 - (10 + len(small) + 1) % 64) % 64) + '\n'
    z.writestr('lon_deg.npy', b'\x93NUMPY\x01\x00' + struct.pack('<H', len(small)) + small.encode() + bytes(8))
