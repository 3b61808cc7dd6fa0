; Thesis section 7.1.2, table 7.3: replace the old device with the new one. The manipulator holds the
; new device at the start, the valve is on, the tool lies on the tool stand; at the end the new device
; is installed, the valve is on again and the manipulator holds the old device. The optimal plan has 18
; steps: Approach(tool), PutDown(new device), PickUp(tool), Approach(valve), Switch(valve),
; Approach(new device), PutDown(tool), PickUp(new device), Approach(old device), Install(old, new),
; Approach(tool), PutDown(old device), PickUp(tool), Approach(valve), Switch(valve), Approach(old device),
; PutDown(tool), PickUp(old device).
; The thesis does not say where the vehicle starts, only that it is away from the tool (the plan begins
; with Approach(tool)). It starts at the device site: global navigation's Operation brings it to the
; target, which here is the device to replace. (A separate arrival place gives the same optimal plan.)
; Enforced hill-climbing may take 19 steps: a free Approach ties with Approach(tool) under hFF, because
; the relaxation keeps the vehicle at every place it has been, and the tie-break decides.
(define (problem device-replacement-table-7-3)
  (:domain rov-device-replacement)
  (:objects tool - tool
            new-device old-device - device
            valve - valve
            tool-stand valve-panel device-site - place)
  (:init (rov-at device-site)
         (at tool tool-stand) (loose tool) (storage tool-stand)
         (at valve valve-panel) (valve-state valve on) (toggle on off) (toggle off on)
         (at old-device device-site) (installed old-device) (isolates valve device-site)
         (holding new-device) (loose new-device))
  (:goal (and (installed new-device) (valve-state valve on) (holding old-device))))
