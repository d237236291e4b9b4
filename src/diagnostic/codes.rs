//! The stable diagnostic codes. Each has a default severity, a one-line
//! summary (SARIF `shortDescription`) and an explanation in fixed sections
//! (what it means, why it matters, an example, the fix) shown by
//! `guidec explain CODE`.

use serde::{Serialize, Serializer};

macro_rules! codes {
    ($( $(#[$doc:meta])* $variant:ident = $name:literal, $sev:ident, $summary:literal, $explain:literal; )*) => {
        /// A stable diagnostic code.
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub enum Code { $( $(#[$doc])* $variant, )* }

        impl Code {
            pub const ALL: &'static [Code] = &[ $( Code::$variant, )* ];

            /// The code as written in output and in `# error:` annotations.
            pub fn as_str(self) -> &'static str {
                match self { $( Code::$variant => $name, )* }
            }

            pub fn default_severity(self) -> super::Severity {
                match self { $( Code::$variant => super::Severity::$sev, )* }
            }

            pub fn summary(self) -> &'static str {
                match self { $( Code::$variant => $summary, )* }
            }

            pub fn explanation(self) -> &'static str {
                match self { $( Code::$variant => $explain, )* }
            }

            pub fn from_name(name: &str) -> Option<Code> {
                match name { $( $name => Some(Code::$variant), )* _ => None }
            }
        }
    };
}

codes! {
    UnsupportedPhrase = "unsupported-phrase", Error,
        "the mission text is not a sentence the mission language understands",
        "What: a sentence of the task could not be read by the grammar.\nWhy: guessing what an unparsed instruction means could send the boat somewhere unintended.\nExample: `circel the left fountain`\nFix: use one of the verbs the help line lists, e.g. `circle the left fountain`.";
    UnknownLandmark = "unknown-landmark", Error,
        "the text names a landmark or region the map does not have",
        "What: a name in the mission matches no feature, alias or region of the map.\nWhy: the compiler cannot place an objective or constraint it cannot find.\nExample: `go to the boathouse` on a map without a boathouse.\nFix: use a name from the map (the help line lists close ones) or add the feature to the map.";
    AmbiguousLandmark = "ambiguous-landmark", Error,
        "a name matches several landmarks where one is needed",
        "What: a name such as `the fountain` matches several features.\nWhy: the boat would have to pick one at random.\nExample: `go around the fountain` on a lake with three fountains.\nFix: name one of the candidates, e.g. `the left fountain`.";
    OutOfMap = "out-of-map", Error,
        "a coordinate lies outside the map",
        "What: a coordinate (map metres or latitude/longitude) falls outside the map's extent.\nWhy: the vehicle has no map, no TSUM and no geofence there.\nExample: `visit (400, 25)` on a 112 m map.\nFix: check the numbers and the frame: `(x, y)` is metres east and north of the south-west corner.";
    Unreachable = "unreachable", Error,
        "a goal lies on land, inside an obstacle, or in water not connected to the start",
        "What: the goal cannot be reached by water from where the mission starts.\nWhy: the policy would drive into an obstacle or never finish.\nExample: `visit (56, 58)` where the central fountain stands.\nFix: move the goal into open water connected to the start.";
    Conflict = "conflict", Error,
        "an objective contradicts a constraint",
        "What: the mission asks to be somewhere that a constraint forbids.\nWhy: no run can satisfy both; the monitor would report a violation every time.\nExample: `visit the dock` with `avoid the south half` when the dock is in the south half.\nFix: drop or narrow one of them.";
    InfeasibleBudget = "infeasible-budget", Error,
        "the localization or time budget cannot be met by any run",
        "What: the mission needs more GPS fixes, or more time, than it allows.\nWhy: the run would fail its budget before it starts.\nExample: `use GPS at most 0 times` with three waypoints far apart.\nFix: raise the budget or drop goals; the message shows the estimate it used.";
    Yaml = "yaml", Error,
        "the YAML file is not well-formed",
        "What: the YAML parser rejected the file.\nWhy: nothing after a syntax error can be trusted.\nExample: a tab used for indentation, an unclosed quote.\nFix: correct the syntax at the labelled position.";
    YamlBudget = "yaml-budget", Error,
        "the YAML file exceeds the parser's safety budget (aliases, depth, size)",
        "What: the document expands beyond the limits the parser enforces (alias bombs, deep nesting).\nWhy: unbounded expansion is a denial-of-service vector.\nExample: the 'billion laughs' alias chain.\nFix: write the mission without alias chains or deep nesting.";
    UnknownKey = "unknown-key", Error,
        "a key of the mission file is not part of the schema",
        "What: the YAML mapping has a key the schema does not define.\nWhy: a misspelt key is silently ignored by most tools; here it is an error so no setting is lost.\nExample: `constriants:` instead of `constraints:`.\nFix: use the key the help line suggests.";
    MissingField = "missing-field", Error,
        "a required key is missing",
        "What: the mission file lacks a required key (`task`).\nWhy: without a task there is nothing to compile.\nExample: a YAML file with only `mission:` and `map:`.\nFix: add the key.";
    TypeMismatch = "type-mismatch", Error,
        "a value has the wrong type",
        "What: a key's value has the wrong YAML type (text where a number is needed, a list where text is).\nWhy: the value cannot be interpreted.\nExample: `max_fixes: lots`.\nFix: write a value of the type the message names.";
    MissingMap = "missing-map", Error,
        "the map the mission names cannot be found or read",
        "What: no map folder with a readable `map.yaml` was found for the mission's map.\nWhy: names and coordinates resolve against the map.\nExample: `map: lakee`.\nFix: name a folder under `maps/` or give a path, or pass `--map`.";
    InvalidMap = "invalid-map", Error,
        "the map file is malformed",
        "What: the map's `map.yaml` is not valid YAML or violates the map schema.\nWhy: every stage relies on the map's geometry.\nExample: a fountain without a radius.\nFix: correct the map file at the labelled position.";
    InvalidUtf8 = "invalid-utf8", Error,
        "the file is not valid UTF-8 text",
        "What: the file contains bytes that are not UTF-8.\nWhy: mission text must be read exactly; guessing an encoding loses data.\nExample: a Latin-1 file, or a binary file given by mistake.\nFix: save the file as UTF-8.";
    InputTooLarge = "input-too-large", Error,
        "the file is larger than a mission can be",
        "What: the file exceeds the input size limit (1 MiB).\nWhy: bounded memory and time for every input.\nExample: a log file passed to `guidec check` by mistake.\nFix: check the path.";
    InvalidQuantity = "invalid-quantity", Error,
        "a number is negative, zero where it must be positive, or absurd",
        "What: a distance, speed, time or count is out of its meaningful range.\nWhy: a negative clearance or a 1000 m/s speed limit is a typo, not an intention.\nExample: `keep -3 m from the dock`.\nFix: write a value in the range the message gives.";
    WrongUnit = "wrong-unit", Error,
        "a quantity has a unit of the wrong kind",
        "What: a quantity's unit does not fit where it is used (a time where a distance is needed).\nWhy: `keep 3 s from the dock` has no meaning.\nExample: `within 5 m` as a time limit.\nFix: use a unit of the kind the message names.";
    MissingUnit = "missing-unit", Warning,
        "a quantity has no unit; one was assumed",
        "What: a number was written without a unit; the compiler assumed the unit it names.\nWhy: explicit units avoid metre/second confusion.\nExample: `keep 3 from the dock`.\nFix: write the unit: `keep 3 m from the dock`.";
    EmptyTask = "empty-task", Error,
        "the task text is empty",
        "What: the `task` is empty or only whitespace.\nWhy: there is nothing to compile.\nExample: `task: \"\"`.\nFix: write the task.";
    ExpectedRegion = "expected-region", Error,
        "an instruction needs an area but got a point",
        "What: `explore`, `stay within` and `no GPS in` need an area (a quadrant, a half, a named region, the area around a landmark).\nWhy: a point has no area to cover or to stay inside.\nExample: `explore (40, 25)`.\nFix: name an area, e.g. `explore the area around (40, 25)`.";
    UnknownPolicy = "unknown-policy", Error,
        "the policy is neither a known method nor an existing path",
        "What: `policy:` names no method of Table I and no model folder.\nWhy: the plan must bind a real policy.\nExample: `policy: gsac`.\nFix: use one of g-sac, sac, sac-p, b-sac, cvar, raa, heu, g-ppo, or a path to a model folder.";
    NoObjective = "no-objective", Warning,
        "the mission has constraints but no objective",
        "What: the task only constrains the boat; it says nowhere to go.\nWhy: the executor will hold position; evaluation pairs such tasks with a transit goal.\nExample: `avoid the central fountain.` alone.\nFix: add an objective such as `go to (90, 90)`.";
    MisplacedClause = "misplaced-clause", Warning,
        "an objective was written in the constraints list",
        "What: an item of `constraints:` is an objective (go to, visit, explore ...).\nWhy: constraints are checked, objectives are pursued; it is treated as an objective after the task's.\nExample: `constraints: [visit the dock]`.\nFix: move it into `task:`.";
    ObjectiveUnmet = "objective-unmet", Error,
        "a run ended without meeting an objective of the mission",
        "What: `guidec run` judged the trajectory against the objective and it was not met (a goal not reached within its tolerance, a path left its 3.5 m corridor or was not covered).\nWhy: the vehicle did not do what the mission text asked; the label says where and when it failed.\nExample: `go around the left fountain` not met: left the 3.5 m corridor at t = 88 s.\nFix: look at the trajectory plot and the log around that time: a larger time budget, another policy, or a mission the vehicle can fly (more clearance, fewer goals).";
    ConstraintViolated = "constraint-violated", Error,
        "a run broke a constraint of the mission",
        "What: during `guidec run` the trajectory broke a constraint (entered an avoided area, came too close, left a stay-within region, took a fix in a no-GPS zone, went over budget, speed or time).\nWhy: constraints are the mission's safety and stealth rules; one broken is a failed run whatever the objectives did.\nExample: `avoid the top-right quadrant` violated at t = 41 s, (85.2, 90.1).\nFix: check the plan's route and the policy's behaviour near the cited place; tighten the constraint's distance or pick a policy that respects it.";
    RunAborted = "run-aborted", Error,
        "a run was stopped by a failsafe before it finished",
        "What: the executor stopped the run early: the link to the vehicle was lost past the abort timeout, or the vehicle could not be commanded.\nWhy: an unsupervised boat must not go on without its ground station; the vehicle holds position.\nExample: `link lost: nothing heard for 10.0 s`.\nFix: check the radio link or the `--link` address; the log shows the last state the executor knew.";
}

impl Serialize for Code {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

impl std::fmt::Display for Code {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_are_unique() {
        let mut seen = std::collections::HashSet::new();
        for &c in Code::ALL {
            assert!(seen.insert(c.as_str()), "duplicate code {}", c);
            assert_eq!(Code::from_name(c.as_str()), Some(c));
            assert!(c.explanation().contains("Fix:"), "{c} lacks a Fix section");
        }
    }
}
