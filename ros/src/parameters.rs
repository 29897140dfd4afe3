//! A node's parameters, as rclcpp keeps them: each declared with a value, a description, a
//! range and whether it is read-only; overrides from the command line applied at declaration
//! (of the declared type, else an error, as rclcpp's); reads, lists (`ListParameters`' prefixes
//! and depth) and sets that a service request asks for, with the reason when a set is refused.
//! Pure: the services that carry the requests are in [`crate::services`].

use crate::params::{Overrides, Value};

/// A numeric range (`rcl_interfaces/msg/{Integer,FloatingPoint}Range`; step 0 = any value).
#[derive(Debug, Clone, PartialEq)]
pub enum Range {
    Integer { from: i64, to: i64 },
    Double { from: f64, to: f64 },
}

/// One declared parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct Declaration {
    pub name: String,
    pub value: Value,
    pub description: String,
    /// Not settable once the node runs (an override at start still applies, as in rclcpp).
    pub read_only: bool,
    /// Given by the scenario or the command line: not even an override may change it.
    pub fixed: bool,
    pub range: Option<Range>,
    /// Plain-language constraints beyond the range.
    pub constraints: String,
}

impl Declaration {
    pub fn new(name: &str, value: Value, description: &str) -> Declaration {
        Declaration {
            name: name.into(),
            value,
            description: description.into(),
            read_only: true,
            fixed: false,
            range: None,
            constraints: String::new(),
        }
    }
    /// Given by the scenario or the command line: read-only, and no override may change it.
    pub fn fixed(mut self) -> Declaration {
        self.fixed = true;
        self.constraints = "given by the scenario or the command line".into();
        self
    }
    /// Settable at run time.
    pub fn settable(mut self) -> Declaration {
        self.read_only = false;
        self
    }
    pub fn range(mut self, r: Range) -> Declaration {
        self.range = Some(r);
        self
    }
    pub fn constraints(mut self, c: &str) -> Declaration {
        self.constraints = c.into();
        self
    }

    fn check(&self, v: &Value) -> Result<(), String> {
        if std::mem::discriminant(v) != std::mem::discriminant(&self.value) {
            return Err(format!(
                "parameter `{}` is of type {}, not {} (`{v}`)",
                self.name,
                self.value.type_name(),
                v.type_name()
            ));
        }
        match (&self.range, v) {
            (Some(Range::Double { from, to }), Value::Double(x)) if !(from <= x && x <= to) => {
                Err(format!("parameter `{}` must be between {from} and {to}, got {x}", self.name))
            }
            (Some(Range::Integer { from, to }), Value::Integer(x)) if !(from <= x && x <= to) => {
                Err(format!("parameter `{}` must be between {from} and {to}, got {x}", self.name))
            }
            _ => Ok(()),
        }
    }
}

/// An override that could not be applied.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct OverrideError(pub String);

/// The parameters of one node, in name order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ParameterTable {
    decls: Vec<Declaration>,
}

/// What a set changed, for `/parameter_events`.
#[derive(Debug, Clone, PartialEq)]
pub struct Change {
    pub name: String,
    pub value: Value,
}

impl ParameterTable {
    /// Declares `d` (a second declaration of a name replaces the first).
    pub fn declare(&mut self, d: Declaration) {
        match self.decls.binary_search_by(|x| x.name.cmp(&d.name)) {
            Ok(i) => self.decls[i] = d,
            Err(i) => self.decls.insert(i, d),
        }
    }

    /// Applies the overrides that reach node `fqn`. An override of the wrong type or out of
    /// range is an error naming it and where it came from; the names of overrides that match
    /// no declared parameter are returned (rclcpp ignores them).
    pub fn apply_overrides(&mut self, fqn: &str, o: &Overrides) -> Result<Vec<(String, String)>, OverrideError> {
        let mut unused = Vec::new();
        for (name, value, key) in o.for_node(fqn) {
            match self.decls.iter_mut().find(|d| d.name == name) {
                None => unused.push((name, key)),
                Some(d) if d.fixed => {
                    return Err(OverrideError(format!(
                        "node {fqn}: parameter `{name}` (from `{key}`) is {}; it cannot be overridden",
                        d.constraints
                    )));
                }
                Some(d) => {
                    let value = match (&d.value, value) {
                        // rclcpp refuses an integer for a double parameter; so do we, but say how to write it.
                        (Value::Double(_), Value::Integer(i)) => {
                            return Err(OverrideError(format!("node {fqn}: parameter `{name}` (from `{key}`) is a double; write {i}.0, not {i} (an integer)")))
                        }
                        (_, v) => v,
                    };
                    d.check(&value).map_err(|e| OverrideError(format!("node {fqn}: {e} (from `{key}`)")))?;
                    d.value = value;
                }
            }
        }
        Ok(unused)
    }

    pub fn get(&self, name: &str) -> Option<&Value> {
        self.describe(name).map(|d| &d.value)
    }

    pub fn describe(&self, name: &str) -> Option<&Declaration> {
        self.decls.binary_search_by(|x| x.name.as_str().cmp(name)).ok().map(|i| &self.decls[i])
    }

    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.decls.iter().map(|d| d.name.as_str())
    }

    /// `ListParameters`: with no prefixes, the names with fewer than `depth` dots (0: all);
    /// else those equal to a prefix or under `prefix.` within `depth` more levels. The
    /// prefixes returned are the distinct namespaces (up to the last `.`) of the names listed.
    pub fn list(&self, prefixes: &[String], depth: u64) -> (Vec<String>, Vec<String>) {
        let within = |rest: &str| depth == 0 || (rest.matches('.').count() as u64) < depth;
        let mut names = Vec::new();
        let mut spaces: Vec<String> = Vec::new();
        for n in self.names() {
            let hit = if prefixes.is_empty() {
                within(n)
            } else {
                prefixes.iter().any(|p| {
                    n == p
                        || n.strip_prefix(p.as_str())
                            .and_then(|r| r.strip_prefix('.'))
                            .is_some_and(|r| within(&format!(".{r}")))
                })
            };
            if hit {
                names.push(n.to_string());
                if let Some((ns, _)) = n.rsplit_once('.') {
                    if !spaces.iter().any(|s| s == ns) {
                        spaces.push(ns.to_string());
                    }
                }
            }
        }
        (names, spaces)
    }

    /// Sets one parameter at run time, or says why not.
    pub fn set(&mut self, name: &str, value: Option<Value>) -> Result<Change, String> {
        let Some(i) = self.decls.iter().position(|d| d.name == name) else {
            return Err(format!("parameter `{name}` is not declared"));
        };
        let d = &self.decls[i];
        if d.fixed {
            return Err(format!("parameter `{name}` is read-only: it is {}", d.constraints));
        }
        if d.read_only {
            return Err(format!("parameter `{name}` is read-only while the node runs (set it at start with --ros-args -p {name}:=... or --params-file)"));
        }
        let Some(value) = value else { return Err(format!("parameter `{name}` cannot be undeclared")) };
        d.check(&value)?;
        self.decls[i].value = value.clone();
        Ok(Change { name: name.to_string(), value })
    }

    /// Sets several parameters, all or none.
    pub fn set_atomically(&mut self, values: Vec<(String, Option<Value>)>) -> Result<Vec<Change>, String> {
        let mut trial = self.clone();
        let changes = values.into_iter().map(|(n, v)| trial.set(&n, v)).collect::<Result<Vec<_>, _>>()?;
        *self = trial;
        Ok(changes)
    }

    /// The value of a double parameter (declared by the caller, so present and typed).
    pub fn double(&self, name: &str) -> f64 {
        match self.get(name) {
            Some(Value::Double(d)) => *d,
            other => panic!("parameter {name} is not a declared double: {other:?}"),
        }
    }
    pub fn integer(&self, name: &str) -> i64 {
        match self.get(name) {
            Some(Value::Integer(i)) => *i,
            other => panic!("parameter {name} is not a declared integer: {other:?}"),
        }
    }
    pub fn string(&self, name: &str) -> &str {
        match self.get(name) {
            Some(Value::String(s)) => s,
            other => panic!("parameter {name} is not a declared string: {other:?}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> ParameterTable {
        let mut t = ParameterTable::default();
        t.declare(
            Declaration::new("timeout", Value::Double(5.0), "s")
                .settable()
                .range(Range::Double { from: 1e-3, to: 3.2e7 }),
        );
        t.declare(Declaration::new("gains.beta", Value::Double(30.0), "β"));
        t.declare(Declaration::new("gains.ks", Value::Double(50.0), "ks"));
        t.declare(Declaration::new("player", Value::Integer(1), "i").fixed());
        t.declare(Declaration::new("use_sim_time", Value::Bool(false), "").settable());
        t
    }

    #[test]
    fn overrides_apply_at_declaration_with_their_type() {
        let mut t = table();
        let mut o = Overrides::default();
        o.set("/**", "gains.beta", Value::Double(40.0));
        o.set("/**", "nothing", Value::Bool(true));
        let unused = t.apply_overrides("/nash/player_1", &o).unwrap();
        assert_eq!(t.double("gains.beta"), 40.0, "a read-only parameter takes its override at start");
        assert_eq!(unused, vec![("nothing".to_string(), "/**".to_string())]);
        let mut o = Overrides::default();
        o.set("/nash/player_1", "timeout", Value::Integer(2));
        let e = table().apply_overrides("/nash/player_1", &o).unwrap_err().0;
        assert!(e.contains("write 2.0") && e.contains("/nash/player_1"), "{e}");
        let mut o = Overrides::default();
        o.set("/**", "timeout", Value::Double(-1.0));
        assert!(table().apply_overrides("/x", &o).unwrap_err().0.contains("between"));
        let mut o = Overrides::default();
        o.set("/**", "gains.ks", Value::String("one".into()));
        assert!(table().apply_overrides("/x", &o).unwrap_err().0.contains("of type double"));
        let mut o = Overrides::default();
        o.set("/**", "player", Value::Integer(2));
        assert!(table().apply_overrides("/x", &o).unwrap_err().0.contains("cannot be overridden"));
    }

    #[test]
    fn sets_respect_read_only_type_and_range() {
        let mut t = table();
        assert_eq!(t.set("timeout", Some(Value::Double(2.0))).unwrap().value, Value::Double(2.0));
        assert_eq!(t.double("timeout"), 2.0);
        assert!(t.set("gains.beta", Some(Value::Double(1.0))).unwrap_err().contains("read-only while the node runs"));
        assert!(t.set("player", Some(Value::Integer(2))).unwrap_err().contains("given by the scenario"));
        assert!(t.set("timeout", Some(Value::Integer(1))).unwrap_err().contains("type double"));
        assert!(t.set("timeout", Some(Value::Double(0.0))).unwrap_err().contains("between"));
        assert!(t.set("timeout", None).unwrap_err().contains("undeclared"));
        assert!(t.set("nope", Some(Value::Bool(true))).unwrap_err().contains("not declared"));
        // All or none.
        assert!(t
            .set_atomically(vec![
                ("use_sim_time".into(), Some(Value::Bool(true))),
                ("player".into(), Some(Value::Integer(2)))
            ])
            .is_err());
        assert_eq!(t.get("use_sim_time"), Some(&Value::Bool(false)));
        assert_eq!(t.set_atomically(vec![("use_sim_time".into(), Some(Value::Bool(true)))]).unwrap().len(), 1);
    }

    #[test]
    fn list_as_rclcpp_lists() {
        let t = table();
        let (names, prefixes) = t.list(&[], 0);
        assert_eq!(names, ["gains.beta", "gains.ks", "player", "timeout", "use_sim_time"]);
        assert_eq!(prefixes, ["gains"]);
        assert_eq!(t.list(&[], 1).0, ["player", "timeout", "use_sim_time"]);
        assert_eq!(t.list(&["gains".into()], 0).0, ["gains.beta", "gains.ks"]);
        assert_eq!(t.list(&["gain".into()], 0).0, Vec::<String>::new());
    }
}
