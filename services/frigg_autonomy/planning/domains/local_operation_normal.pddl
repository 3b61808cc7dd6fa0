; Thesis section 5.2.2 / 7.3.2: mapping and sampling requested, enough battery. The optimal plan is the two
; requested operations and no Charging.
(define (problem local-operation-normal)
  (:domain rov-local-operation)
  (:objects rov - vehicle
            area1 - area
            site1 - sample-site
            dock1 - dock)
  (:init (battery-enough rov))
  (:goal (and (mapped area1) (sampled site1))))
