# The fleet's inventory for the Sphero bridge (docs/hardware.md): robot id -> Sphero.
adapter: ble                  # or tcp://HOST:PORT (spherov2's TCP adapter: its BLE proxy, or the emulator)
robots:
  leader: SK-1A2B             # shorthand: the Bluetooth name printed on the robot
  f1:
    name: SK-3C4D
    heading_offset_deg: 0.0   # written by swarm calibrate bridge
    speed_per_mps: 127.5
  f2:
    address: C4:7E:11:22:33:44
  f3: SK-5E6F
