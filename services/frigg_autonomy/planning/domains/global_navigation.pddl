; Global navigation of an ROV: thesis section 5.2.1 ("Planning Settings", algorithms 5-8) and
; section 7.1.1 (tables 7.1 and 7.2). Four actions: Launch, Descent, Transit, Operation.
;
; The thesis writes facts as pairs such as (H1, ROV) or (NotStart, ROV). Here a place is an object, so
; (H1, ROV) is (hloc rov h1), (V2, Target) is (vloc target v2), (NotStart, ROV) is (not-started rov),
; (Start, ROV) is (started rov), (NotFinish, Target) is (not-finished target) and (Finish, Target) is
; (finished target). The horizontal symbols h1/h2/h3 and vertical symbols v1/v2/v3 come from
; algorithms 5-8 (see rov_tasks.py); a problem declares only the symbols it uses.
;
; Choices where the thesis is silent:
; - Moves follow the legs of the mission, given as static facts beside the thesis's six: (hroute h1 h2)
;   (hroute h2 h3) and (vroute v1 v2) (vroute v2 v3) for table 7.1. With free moves between any two
;   symbols, enforced hill-climbing with hFF took a 7-step detour (launch, descent v1 v3, descent v3 v2,
;   ...) because the relaxed plan cannot tell it from the right move; table 7.2 has every method find
;   the six-step plan, and the legs make the optimal plan the only sensible one.
; - "Descent" is every vertical move, down or up: table 7.1 ends with Descent (V2, V3), back to the
;   surface. Descent and Transit need the vehicle launched.
; - Transit needs the vehicle at the target's depth, as section 5.2.1 says (vloc rov = V2). The target is
;   a parameter so the precondition can name its depth.
; - Operation needs the vehicle at the target in both planes; it stands for the whole local operation,
;   which local_operation.pddl refines.
; - Plain STRIPS with typing (no negative preconditions or equality), so pyperplan 2.1 reads it too.
(define (domain rov-global-navigation)
  (:requirements :strips :typing)
  (:types locatable place - object
          vehicle site - locatable
          hpos vpos - place)
  (:predicates
    (hloc ?x - locatable ?h - hpos)
    (vloc ?x - locatable ?v - vpos)
    (hroute ?from ?to - hpos)
    (vroute ?from ?to - vpos)
    (not-started ?r - vehicle)
    (started ?r - vehicle)
    (not-finished ?t - site)
    (finished ?t - site))

  (:action launch
    :parameters (?r - vehicle)
    :precondition (not-started ?r)
    :effect (and (started ?r) (not (not-started ?r))))

  (:action descent
    :parameters (?r - vehicle ?from ?to - vpos)
    :precondition (and (started ?r) (vroute ?from ?to) (vloc ?r ?from))
    :effect (and (vloc ?r ?to) (not (vloc ?r ?from))))

  (:action transit
    :parameters (?r - vehicle ?from ?to - hpos ?v - vpos ?t - site)
    :precondition (and (started ?r) (hroute ?from ?to) (hloc ?r ?from) (vloc ?r ?v) (vloc ?t ?v))
    :effect (and (hloc ?r ?to) (not (hloc ?r ?from))))

  (:action operation
    :parameters (?r - vehicle ?t - site ?h - hpos ?v - vpos)
    :precondition (and (started ?r) (not-finished ?t) (hloc ?r ?h) (hloc ?t ?h) (vloc ?r ?v) (vloc ?t ?v))
    :effect (and (finished ?t) (not (not-finished ?t)))))
