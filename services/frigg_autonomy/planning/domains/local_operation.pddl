; Local operation of an ROV: thesis section 5.2.2 (Mapping, Sampling, Charging) and section 7.3.2.
; Mapping follows fixed setpoints over an area, Sampling goes to a site along a planned path, Charging
; homes to a dock and charges. Charging is never requested by the goal; when the power system reports
; LOW-BATTERY the sub-planner replans, Charging comes first, and after ENOUGH-BATTERY the requested
; operations carry on.
;
; Choices where the thesis is silent:
; - The battery is two facts, (battery-low ?r) and (battery-enough ?r); the power system sets them and a
;   replan reads them. Mapping and Sampling need enough battery; Charging needs a low one, so a plan with
;   enough battery never contains Charging.
; - Operations do not drain the battery in the model: the thesis treats LOW-BATTERY as an event that
;   triggers a replan, not as something the planner predicts.
; - Where the vehicle is does not enter the plan: the path planners inside Sampling and Charging and the
;   setpoints of Mapping take it there.
; - Plain STRIPS with typing (no negative preconditions or equality), so pyperplan 2.1 reads it too.
(define (domain rov-local-operation)
  (:requirements :strips :typing)
  (:types vehicle area sample-site dock - object)
  (:predicates
    (battery-low ?r - vehicle)
    (battery-enough ?r - vehicle)
    (mapped ?a - area)
    (sampled ?s - sample-site))

  (:action mapping
    :parameters (?r - vehicle ?a - area)
    :precondition (battery-enough ?r)
    :effect (mapped ?a))

  (:action sampling
    :parameters (?r - vehicle ?s - sample-site)
    :precondition (battery-enough ?r)
    :effect (sampled ?s))

  (:action charging
    :parameters (?r - vehicle ?d - dock)
    :precondition (battery-low ?r)
    :effect (and (battery-enough ?r) (not (battery-low ?r)))))
