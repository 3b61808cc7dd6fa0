; Thesis section 5.2.2 / 7.3.2: mapping and sampling requested, the power system reports LOW-BATTERY.
; The optimal plan starts with Charging (not requested) and then carries out the requested operations.
(define (problem local-operation-low-battery)
  (:domain rov-local-operation)
  (:objects rov - vehicle
            area1 - area
            site1 - sample-site
            dock1 - dock)
  (:init (battery-low rov))
  (:goal (and (mapped area1) (sampled site1))))
