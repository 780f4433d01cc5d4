"""Study protocol files (SPEC §5): the schema, its defaults (the paper's study) and the loader.

A protocol is one YAML file in `study_protocols/`. Every field has the paper's value as its
default, so a protocol only needs the lines where it departs from Li & Zhang (2024); the
shipped `study_protocols/li-zhang-2024.yaml` spells every one out. Unknown keys, wrong types,
out-of-range and inconsistent values are refused by `load_protocol` with a `ProtocolError`
that names the file, the line and the reason.

One module per part of the schema: `trust` (SPEC §3), `autonomy` (SPEC §4), `procedure` and
`surveys` (SPEC §5), `model` (the whole `Protocol`), `loader` (YAML with line numbers).
"""

from app.study.protocol.analysis import AnalysisPlan, PrimaryTest
from app.study.protocol.autonomy import (
    REPAIR_NAMES,
    AutonomySettings,
    RepairSettings,
    RevealSettings,
)
from app.study.protocol.loader import (
    PROTOCOL_DIR,
    ProtocolError,
    default_protocol,
    load_protocol,
    parse_protocol,
    protocol_path,
)
from app.study.protocol.model import DEFAULT_PROTOCOL_NAME, SCHEMA_VERSION, Protocol
from app.study.protocol.outcomes import (
    OUTCOME_NAMES,
    VISITOR_OUTCOMES,
    Outcome,
    Outcomes,
)
from app.study.protocol.procedure import (
    STRATEGIES,
    Completion,
    Condition,
    Limits,
    MainSettings,
    PracticeSettings,
    Texts,
)
from app.study.protocol.surveys import (
    AttentionCheck,
    AttentionChecks,
    ChoiceItem,
    Demographics,
    Item,
    NasaTlx,
    Surveys,
    TrustProbe,
    TrustSurvey,
)
from app.study.protocol.trust import THETA_POP, THETA_POP_SOURCE, TrustModelSettings

__all__ = [
    "DEFAULT_PROTOCOL_NAME",
    "OUTCOME_NAMES",
    "PROTOCOL_DIR",
    "REPAIR_NAMES",
    "SCHEMA_VERSION",
    "STRATEGIES",
    "THETA_POP",
    "THETA_POP_SOURCE",
    "VISITOR_OUTCOMES",
    "AnalysisPlan",
    "AttentionCheck",
    "AttentionChecks",
    "AutonomySettings",
    "ChoiceItem",
    "Completion",
    "Condition",
    "Demographics",
    "Item",
    "Limits",
    "MainSettings",
    "NasaTlx",
    "Outcome",
    "Outcomes",
    "PracticeSettings",
    "PrimaryTest",
    "Protocol",
    "ProtocolError",
    "RepairSettings",
    "RevealSettings",
    "Surveys",
    "Texts",
    "TrustModelSettings",
    "TrustProbe",
    "TrustSurvey",
    "default_protocol",
    "load_protocol",
    "parse_protocol",
    "protocol_path",
]
