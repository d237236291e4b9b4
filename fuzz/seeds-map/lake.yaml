# The paper's lake (GUIDEd Agents, Fig. 3): an open lake with a dock and a
# central, a left and a right fountain. 224 x 224 px at 0.5 m/px: a 112 m
# square. Coordinates are local ENU metres from the south-west corner.
name: lake
title: Paper lake (open water, dock, three fountains)
size_px: [224, 224]
resolution: 0.5
origin: { lat: 25.756100, lon: -80.374200 }   # south-west corner, WGS-84
water:
  - [106, 57]
  - [106, 66]
  - [102.5, 74]
  - [97.5, 81]
  - [92, 87]
  - [86, 93]
  - [79.5, 97.5]
  - [72, 101]
  - [64, 102]
  - [56, 101]
  - [48.5, 100]
  - [40.5, 99]
  - [32.5, 98]
  - [24, 95.5]
  - [16.5, 90.5]
  - [11.5, 82.5]
  - [10, 74]
  - [10.5, 65]
  - [12, 57]
  - [13.5, 49.5]
  - [14.5, 42]
  - [16, 34]
  - [20, 26.5]
  - [25.5, 21]
  - [32.5, 16]
  - [40, 12.5]
  - [47.5, 9.5]
  - [56, 7]
  - [64.5, 7.5]
  - [73, 10.5]
  - [79.5, 16.5]
  - [84, 23.5]
  - [88.5, 30]
  - [93, 35.5]
  - [98, 41.5]
  - [103, 48.5]
features:
  - name: dock
    kind: dock
    aliases: [pier, jetty, landing, home]
    rect: { center: [40, 13.5], size: [4, 10], heading_deg: 0 }
    berth: [40, 20.5]
  - name: central fountain
    kind: fountain
    aliases: [middle fountain, center fountain, big fountain]
    circle: { center: [56, 56], radius: 2.5 }
    outflow: 0.6
  - name: left fountain
    kind: fountain
    aliases: [west fountain]
    circle: { center: [28, 62], radius: 2.0 }
    outflow: 0.4
  - name: right fountain
    kind: fountain
    aliases: [east fountain]
    circle: { center: [84, 62], radius: 2.0 }
    outflow: 0.4
