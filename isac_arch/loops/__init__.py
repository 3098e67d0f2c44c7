"""The ISAC loops, generic: reactive, routine, deliberative (the article's Figure 5).

======================  =====================  =====================================================
loop                    rate                   agents
======================  =====================  =====================================================
reactive                control rate (500 Hz)  encoder / force percepts → actuator (inside its step)
routine                 control rate (500 Hz)  working memory task → routine (tracker) → actuator
deliberative            event-driven           central executive + LTM + internal rehearsal (+ goal)
======================  =====================  =====================================================
"""

from __future__ import annotations

LOOPS: dict[str, dict[str, object]] = {
    "reactive": {"rate": "every control step of the actuator (default 500 Hz)",
                 "agents": ["encoder", "actuator"],
                 "does": "stops the arm on an over-limit contact force or a joint near its limit"},
    "routine": {"rate": "the control rate (default 500 Hz)",
                "agents": ["wms", "routine", "actuator"],
                "does": "executes a well-defined task from working memory: tracks a planned tool-tip path"},
    "deliberative": {"rate": "event-driven (a demonstration, a command)",
                     "agents": ["goal", "executive", "ltm", "rehearsal"],
                     "does": "learns behaviours from demonstrations; plans and rehearses commanded ones"},
}
