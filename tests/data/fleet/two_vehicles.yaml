# A fleet file (docs/fleet.md): scenario paths are relative to this file.
vehicles:
  - {scenario: ../../../scenarios/transit_demo.yaml, vehicle: minerva}
  - {scenario: bluerov2_transit.yaml, vehicle: bluerov2}
