//! Parameter overrides as rcl reads them: values typed from YAML the way `rcl_yaml_param_parser`
//! types them, `--params-file` files in the `ros__parameters` format (node-name keys, namespaces
//! as nested keys, `*` and `**` wildcards), `-p` rules, and which overrides reach which node
//! (rclcpp's rule: every key that matches the node's fully qualified name, in the order the keys
//! first appeared, later values replacing earlier ones).

use std::fmt;

use yaml_rust2::parser::{Event, MarkedEventReceiver, Parser};
use yaml_rust2::scanner::{Marker, TScalarStyle};

/// A parameter value, with the types of `rcl_interfaces/msg/ParameterValue` that YAML can give.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    Bool(bool),
    Integer(i64),
    Double(f64),
    String(String),
    BoolArray(Vec<bool>),
    IntegerArray(Vec<i64>),
    DoubleArray(Vec<f64>),
    StringArray(Vec<String>),
}

impl Value {
    /// The type's name as `ros2 param` prints it.
    pub fn type_name(&self) -> &'static str {
        match self {
            Value::Bool(_) => "bool",
            Value::Integer(_) => "integer",
            Value::Double(_) => "double",
            Value::String(_) => "string",
            Value::BoolArray(_) => "bool array",
            Value::IntegerArray(_) => "integer array",
            Value::DoubleArray(_) => "double array",
            Value::StringArray(_) => "string array",
        }
    }
}

impl fmt::Display for Value {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Value::Bool(b) => write!(f, "{b}"),
            Value::Integer(i) => write!(f, "{i}"),
            Value::Double(d) => write!(f, "{d:?}"),
            Value::String(s) => write!(f, "'{s}'"),
            Value::BoolArray(v) => write!(f, "{v:?}"),
            Value::IntegerArray(v) => write!(f, "{v:?}"),
            Value::DoubleArray(v) => write!(f, "{v:?}"),
            Value::StringArray(v) => write!(f, "{v:?}"),
        }
    }
}

/// A parse error with the place it was found.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct ParamError(pub String);

/// A YAML node with what rcl's typing needs: the scalar's style and tag, and its line.
#[derive(Debug, Clone)]
enum Yaml {
    Scalar { text: String, quoted: bool, str_tag: bool, line: usize },
    Seq(Vec<Yaml>, usize),
    Map(Vec<(Yaml, Yaml)>, usize),
}

impl Yaml {
    fn line(&self) -> usize {
        match self {
            Yaml::Scalar { line, .. } | Yaml::Seq(_, line) | Yaml::Map(_, line) => *line,
        }
    }
}

#[derive(Default)]
struct Builder {
    stack: Vec<(Yaml, Option<Yaml>)>,
    docs: Vec<Yaml>,
    error: Option<String>,
}

impl Builder {
    fn push(&mut self, node: Yaml) {
        match self.stack.last_mut() {
            None => self.docs.push(node),
            Some((Yaml::Seq(items, _), _)) => items.push(node),
            Some((Yaml::Map(entries, _), pending)) => match pending.take() {
                None => *pending = Some(node),
                Some(key) => entries.push((key, node)),
            },
            Some((Yaml::Scalar { .. }, _)) => unreachable!("a scalar is never on the stack"),
        }
    }
}

impl MarkedEventReceiver for Builder {
    fn on_event(&mut self, ev: Event, mark: Marker) {
        let line = mark.line();
        match ev {
            Event::Scalar(text, style, _, tag) => {
                let quoted = matches!(style, TScalarStyle::SingleQuoted | TScalarStyle::DoubleQuoted);
                let str_tag = tag.is_some_and(|t| t.suffix == "str" || t.suffix == "tag:yaml.org,2002:str");
                self.push(Yaml::Scalar { text, quoted, str_tag, line });
            }
            Event::SequenceStart(..) => self.stack.push((Yaml::Seq(Vec::new(), line), None)),
            Event::MappingStart(..) => self.stack.push((Yaml::Map(Vec::new(), line), None)),
            Event::SequenceEnd | Event::MappingEnd => {
                if let Some((node, _)) = self.stack.pop() {
                    self.push(node);
                }
            }
            Event::Alias(_) => {
                self.error.get_or_insert(format!("line {line}: YAML aliases are not supported in parameters"));
            }
            _ => {}
        }
    }
}

fn parse_yaml(text: &str) -> Result<Option<Yaml>, ParamError> {
    let mut b = Builder::default();
    Parser::new_from_str(text).load(&mut b, false).map_err(|e| ParamError(format!("not valid YAML: {e}")))?;
    if let Some(e) = b.error {
        return Err(ParamError(e));
    }
    Ok(b.docs.into_iter().next())
}

/// Types a scalar as `rcl_yaml_param_parser`'s `get_value` does: a `!!str` tag or quotes make a
/// string; else the YAML 1.1 booleans (`true`, `yes`, `on`, `y`, ... in three casings), then an
/// integer in C's `strtoll(.., 0)` syntax (so `0x1f` and octal `017`), then a double (`strtod`,
/// with `.inf`/`.nan`), and anything else is a string.
fn scalar_value(text: &str, quoted: bool, str_tag: bool) -> Value {
    if str_tag || quoted {
        return Value::String(text.to_string());
    }
    const TRUE: [&str; 11] = ["Y", "y", "yes", "Yes", "YES", "true", "True", "TRUE", "on", "On", "ON"];
    const FALSE: [&str; 11] = ["N", "n", "no", "No", "NO", "false", "False", "FALSE", "off", "Off", "OFF"];
    if TRUE.contains(&text) {
        return Value::Bool(true);
    }
    if FALSE.contains(&text) {
        return Value::Bool(false);
    }
    if let Some(i) = c_integer(text) {
        return Value::Integer(i);
    }
    if let Some(d) = c_double(text) {
        return Value::Double(d);
    }
    Value::String(text.to_string())
}

/// `strtoll(text, &end, 0)` consuming the whole text without overflow. strtoll skips leading
/// white space, which a YAML plain scalar never has.
fn c_integer(text: &str) -> Option<i64> {
    let (neg, body) = match text.as_bytes().first()? {
        b'-' => (true, &text[1..]),
        b'+' => (false, &text[1..]),
        _ => (false, text),
    };
    let (radix, digits) = if let Some(h) = body.strip_prefix("0x").or_else(|| body.strip_prefix("0X")) {
        (16, h)
    } else if body.len() > 1 && body.starts_with('0') {
        (8, &body[1..])
    } else {
        (10, body)
    };
    if digits.is_empty() || !digits.chars().all(|c| c.is_digit(radix)) {
        return None;
    }
    let m = u64::from_str_radix(digits, radix).ok()?;
    if neg {
        if m <= i64::MAX as u64 + 1 {
            Some((m as i64).wrapping_neg())
        } else {
            None
        }
    } else {
        i64::try_from(m).ok()
    }
}

/// `strtod` consuming the whole text (decimal and exponent forms, `inf`, `nan`, and YAML's
/// `.inf`/`.nan` spellings that rcl maps), or None. strtod's hexadecimal floats are not taken.
fn c_double(text: &str) -> Option<f64> {
    let yaml_special =
        [".nan", ".NaN", ".NAN", ".inf", ".Inf", ".INF", "+.inf", "+.Inf", "+.INF", "-.inf", "-.Inf", "-.INF"];
    if yaml_special.contains(&text) {
        let v = if text.to_ascii_lowercase().contains("nan") { f64::NAN } else { f64::INFINITY };
        return Some(if text.starts_with('-') { -v } else { v });
    }
    let body = text.trim_start_matches(['+', '-']);
    let lower = body.to_ascii_lowercase();
    if ["inf", "infinity", "nan"].contains(&lower.as_str()) {
        return text.parse::<f64>().ok().or(Some(if text.starts_with('-') {
            f64::NEG_INFINITY
        } else {
            f64::INFINITY
        }));
    }
    // Rust's float syntax is strtod's decimal syntax (digits, one point, optional exponent).
    if body.is_empty() || !body.starts_with(|c: char| c.is_ascii_digit() || c == '.') || text.len() - body.len() > 1 {
        return None;
    }
    text.parse::<f64>().ok()
}

fn value_of(node: &Yaml, what: &str) -> Result<Value, ParamError> {
    match node {
        Yaml::Scalar { text, quoted, str_tag, line } => {
            if text.is_empty() && !quoted {
                return Err(ParamError(format!("line {line}: {what} has no value")));
            }
            Ok(scalar_value(text, *quoted, *str_tag))
        }
        Yaml::Seq(items, line) => {
            let values: Vec<Value> = items.iter().map(|i| value_of(i, what)).collect::<Result<_, _>>()?;
            let Some(first) = values.first() else {
                return Err(ParamError(format!(
                    "line {line}: {what} is an empty sequence, which has no type (rcl refuses it too)"
                )));
            };
            macro_rules! same {
                ($variant:ident, $array:ident) => {{
                    let mut out = Vec::with_capacity(values.len());
                    for v in &values {
                        match v {
                            Value::$variant(x) => out.push(x.clone()),
                            other => {
                                return Err(ParamError(format!(
                                    "line {line}: {what}: a sequence must hold one type; it starts with {} and has {} ({other})",
                                    first.type_name(),
                                    other.type_name()
                                )))
                            }
                        }
                    }
                    Value::$array(out)
                }};
            }
            Ok(match first {
                Value::Bool(_) => same!(Bool, BoolArray),
                Value::Integer(_) => same!(Integer, IntegerArray),
                Value::Double(_) => same!(Double, DoubleArray),
                Value::String(_) => same!(String, StringArray),
                _ => return Err(ParamError(format!("line {line}: {what}: nested sequences are not parameter values"))),
            })
        }
        Yaml::Map(_, line) => Err(ParamError(format!("line {line}: {what}: a mapping is not a parameter value"))),
    }
}

/// Parses the value of `-p name:=VALUE` as YAML, typed as rcl types it.
pub fn parse_value(text: &str) -> Result<Value, ParamError> {
    match parse_yaml(text)? {
        None => Err(ParamError("no value".into())),
        Some(node) => value_of(&node, "the value"),
    }
}

/// Is `s` a valid parameter name: tokens of letters, digits and `_` separated by `.` (rcl's
/// lexer also forbids a leading digit in a token).
pub fn valid_param_name(s: &str) -> bool {
    !s.is_empty()
        && s.split('.').all(|t| {
            !t.is_empty()
                && !t.starts_with(|c: char| c.is_ascii_digit())
                && t.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
        })
}

/// The overrides of a command line, in rcl's order: a list of node keys (fully qualified names,
/// possibly with `*`/`**`), each with its parameters; a key's later assignment replaces its
/// earlier one, and keys keep the place where they first appeared.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Overrides {
    pub nodes: Vec<(String, Vec<(String, Value)>)>,
}

impl Overrides {
    /// Sets `name` under node key `node` (a leading `/` is added, as rclcpp does).
    pub fn set(&mut self, node: &str, name: &str, value: Value) {
        let key = if node.starts_with('/') { node.to_string() } else { format!("/{node}") };
        let params = match self.nodes.iter().position(|(k, _)| *k == key) {
            Some(i) => &mut self.nodes[i].1,
            None => {
                self.nodes.push((key, Vec::new()));
                &mut self.nodes.last_mut().expect("just pushed").1
            }
        };
        match params.iter_mut().find(|(n, _)| n == name) {
            Some(p) => p.1 = value,
            None => params.push((name.to_string(), value)),
        }
    }

    /// Reads a params file's text (`source` names it in errors) into these overrides.
    pub fn add_file(&mut self, source: &str, text: &str) -> Result<(), ParamError> {
        let err = |m: String| ParamError(format!("{source}: {m}"));
        let Some(root) = parse_yaml(text).map_err(|e| err(e.0))? else {
            return Err(err("the file is empty (a params file maps node names to `ros__parameters`)".into()));
        };
        let Yaml::Map(entries, _) = root else {
            return Err(err(format!("line {}: the top level must map node names to `ros__parameters`", root.line())));
        };
        self.add_node_entries(&entries, "", source)
    }

    fn add_node_entries(&mut self, entries: &[(Yaml, Yaml)], prefix: &str, source: &str) -> Result<(), ParamError> {
        let err = |line: usize, m: String| ParamError(format!("{source}: line {line}: {m}"));
        for (k, v) in entries {
            let Yaml::Scalar { text: key, line, .. } = k else {
                return Err(err(k.line(), "a key must be a name".into()));
            };
            if key == "ros__parameters" {
                if prefix.is_empty() {
                    return Err(err(
                        *line,
                        "`ros__parameters` needs a node name above it (use `/**` for every node)".into(),
                    ));
                }
                let Yaml::Map(params, _) = v else {
                    return Err(err(
                        v.line(),
                        format!("`ros__parameters` of `{prefix}` must be a mapping of parameter names"),
                    ));
                };
                let node = prefix.to_string();
                self.add_params(&node, params, "", source)?;
                continue;
            }
            let node = format!("{prefix}/{}", key.trim_start_matches('/'));
            for tok in node.trim_start_matches('/').split('/') {
                let ok = tok == "*"
                    || tok == "**"
                    || (!tok.is_empty()
                        && !tok.starts_with(|c: char| c.is_ascii_digit())
                        && tok.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'));
                if !ok {
                    return Err(err(
                        *line,
                        format!(
                            "`{key}` is not a node name or namespace (tokens of letters, digits and _, or * and **)"
                        ),
                    ));
                }
            }
            let Yaml::Map(children, _) = v else {
                return Err(err(
                    v.line(),
                    format!("`{key}` must map to `ros__parameters` (or to node names, as a namespace)"),
                ));
            };
            self.add_node_entries(children, &node, source)?;
        }
        Ok(())
    }

    fn add_params(
        &mut self,
        node: &str,
        params: &[(Yaml, Yaml)],
        prefix: &str,
        source: &str,
    ) -> Result<(), ParamError> {
        for (k, v) in params {
            let Yaml::Scalar { text: key, line, .. } = k else {
                return Err(ParamError(format!("{source}: line {}: a parameter name must be a scalar", k.line())));
            };
            let name = if prefix.is_empty() { key.clone() } else { format!("{prefix}.{key}") };
            if !valid_param_name(&name) {
                return Err(ParamError(format!("{source}: line {line}: `{name}` is not a valid parameter name")));
            }
            match v {
                Yaml::Map(children, _) => self.add_params(node, children, &name, source)?,
                _ => {
                    let value = value_of(v, &format!("parameter `{name}` of `{node}`"))
                        .map_err(|e| ParamError(format!("{source}: {}", e.0)))?;
                    self.set(node, &name, value);
                }
            }
        }
        Ok(())
    }

    /// The overrides that reach the node `fqn` (e.g. `/nash/player_1`): every matching key's
    /// parameters, keys in order, later values replacing earlier ones. Each value comes with
    /// the key it came from.
    pub fn for_node(&self, fqn: &str) -> Vec<(String, Value, String)> {
        let mut out: Vec<(String, Value, String)> = Vec::new();
        for (key, params) in &self.nodes {
            if !node_key_matches(key, fqn) {
                continue;
            }
            for (n, v) in params {
                match out.iter_mut().find(|(m, _, _)| m == n) {
                    Some(e) => {
                        e.1 = v.clone();
                        e.2 = key.clone();
                    }
                    None => out.push((n.clone(), v.clone(), key.clone())),
                }
            }
        }
        out
    }
}

/// rclcpp's match of a node key against a fully qualified node name: `/*` stands for one
/// token, `/**` for any number of tokens (none included).
pub fn node_key_matches(key: &str, fqn: &str) -> bool {
    fn m(p: &[&str], n: &[&str]) -> bool {
        match p.split_first() {
            None => n.is_empty(),
            Some((&"**", rest)) => (0..=n.len()).any(|k| m(rest, &n[k..])),
            Some((&"*", rest)) => !n.is_empty() && m(rest, &n[1..]),
            Some((t, rest)) => n.first() == Some(t) && m(rest, &n[1..]),
        }
    }
    let p: Vec<&str> = key.trim_start_matches('/').split('/').filter(|t| !t.is_empty()).collect();
    let n: Vec<&str> = fqn.trim_start_matches('/').split('/').filter(|t| !t.is_empty()).collect();
    m(&p, &n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_are_typed_as_rcl_types_them() {
        let v = |s: &str| parse_value(s).unwrap();
        assert_eq!(v("true"), Value::Bool(true));
        assert_eq!(v("yes"), Value::Bool(true));
        assert_eq!(v("Off"), Value::Bool(false));
        assert_eq!(v("'true'"), Value::String("true".into()));
        assert_eq!(v("\"1\""), Value::String("1".into()));
        assert_eq!(v("!!str 12"), Value::String("12".into()));
        assert_eq!(v("12"), Value::Integer(12));
        assert_eq!(v("-3"), Value::Integer(-3));
        assert_eq!(v("0x1f"), Value::Integer(31));
        assert_eq!(v("017"), Value::Integer(15));
        assert_eq!(v("2.0"), Value::Double(2.0));
        assert_eq!(v("1e3"), Value::Double(1000.0));
        assert_eq!(v(".5"), Value::Double(0.5));
        assert_eq!(v("-.inf"), Value::Double(f64::NEG_INFINITY));
        assert!(matches!(v(".nan"), Value::Double(d) if d.is_nan()));
        assert_eq!(v("hello"), Value::String("hello".into()));
        assert_eq!(v("1.2.3"), Value::String("1.2.3".into()));
        assert_eq!(v("99999999999999999999"), Value::Double(1e20));
        assert_eq!(v("[1, 2, 3]"), Value::IntegerArray(vec![1, 2, 3]));
        assert_eq!(v("[1.5, 2.0]"), Value::DoubleArray(vec![1.5, 2.0]));
        assert_eq!(v("[a, 'b']"), Value::StringArray(vec!["a".into(), "b".into()]));
        assert_eq!(v("[on, false]"), Value::BoolArray(vec![true, false]));
        assert!(parse_value("[1, 2.0]").unwrap_err().0.contains("one type"));
        assert!(parse_value("[]").is_err());
        assert!(parse_value("{a: 1}").is_err());
        assert!(parse_value("[[1]]").is_err());
        assert!(parse_value("").is_err());
        assert!(parse_value("[1, 2").is_err());
    }

    #[test]
    fn params_files_in_the_ros_parameters_format() {
        let mut o = Overrides::default();
        o.add_file(
            "f.yaml",
            "/**:\n  ros__parameters:\n    use_sim_time: true\n    timeout: 2.0\n\
             /nash/player_1:\n  ros__parameters:\n    timeout: 3.0\n    gains:\n      beta: 40.0\n\
             nash:\n  player_2:\n    ros__parameters:\n      timeout: 4.0\n\
             /nash/*:\n  ros__parameters:\n    startup_timeout: 9.0\n",
        )
        .unwrap();
        let p1 = o.for_node("/nash/player_1");
        let get = |v: &[(String, Value, String)], n: &str| v.iter().find(|(m, _, _)| m == n).map(|x| x.1.clone());
        assert_eq!(get(&p1, "use_sim_time"), Some(Value::Bool(true)));
        assert_eq!(get(&p1, "timeout"), Some(Value::Double(3.0)));
        assert_eq!(get(&p1, "gains.beta"), Some(Value::Double(40.0)));
        assert_eq!(get(&p1, "startup_timeout"), Some(Value::Double(9.0)));
        let p2 = o.for_node("/nash/player_2");
        assert_eq!(get(&p2, "timeout"), Some(Value::Double(4.0)));
        assert_eq!(get(&p2, "gains.beta"), None);
        let other = o.for_node("/g2/coordinator");
        assert_eq!(get(&other, "timeout"), Some(Value::Double(2.0)));
        assert_eq!(get(&other, "startup_timeout"), None);
        // A bare node name is a node in the root namespace, as in rclcpp.
        let mut o = Overrides::default();
        o.add_file("g.yaml", "coordinator:\n  ros__parameters:\n    timeout: 1.0\n").unwrap();
        assert!(o.for_node("/nash/coordinator").is_empty());
        assert_eq!(o.for_node("/coordinator").len(), 1);
    }

    #[test]
    fn later_keys_and_later_values_win() {
        let mut o = Overrides::default();
        o.set("/nash/player_1", "timeout", Value::Double(1.0));
        o.set("/**", "timeout", Value::Double(2.0));
        assert_eq!(o.for_node("/nash/player_1")[0].1, Value::Double(2.0));
        let mut o = Overrides::default();
        o.set("/**", "timeout", Value::Double(2.0));
        o.set("/nash/player_1", "timeout", Value::Double(1.0));
        o.set("/**", "timeout", Value::Double(3.0));
        // `/**` first appeared first: the node's own key still wins.
        assert_eq!(o.for_node("/nash/player_1")[0].1, Value::Double(1.0));
        assert_eq!(o.for_node("/nash/player_2")[0].1, Value::Double(3.0));
    }

    #[test]
    fn bad_params_files_name_the_place() {
        let e = |t: &str| Overrides::default().add_file("bad.yaml", t).unwrap_err().0;
        assert!(e("").contains("empty"));
        assert!(e("- 1\n- 2\n").contains("top level"));
        assert!(e("/**:\n  ros__parameters:\n    x: [1, a]\n").contains("line 3"));
        assert!(e("ros__parameters:\n  x: 1\n").contains("node name"));
        assert!(e("/**:\n  ros__parameters:\n    1x: 1\n").contains("`1x`"));
        assert!(e("/**:\n  ros__parameters:\n    x: \n").contains("no value"));
        assert!(e("/n-1:\n  ros__parameters:\n    x: 1\n").contains("`/n-1`"));
        assert!(e("a: &x {b: 1}\nc: *x\n").contains("aliases"));
        assert!(e("/**: [\n").contains("YAML"));
    }

    #[test]
    fn node_keys() {
        assert!(node_key_matches("/**", "/nash/player_1"));
        assert!(node_key_matches("/**", "/coordinator"));
        assert!(node_key_matches("/nash/*", "/nash/player_1"));
        assert!(!node_key_matches("/*", "/nash/player_1"));
        assert!(node_key_matches("/**/player_1", "/nash/player_1"));
        assert!(node_key_matches("/**/player_1", "/player_1"));
        assert!(!node_key_matches("/**/player_1", "/nash/player_11"));
        assert!(node_key_matches("/nash/**", "/nash/a/b"));
        assert!(!node_key_matches("/nash/player_1", "/nash/player_2"));
    }
}
