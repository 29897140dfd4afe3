//! The ROS 2 command line as rcl parses it: any number of `--ros-args ... [--]` blocks among the
//! program's own arguments, holding remap rules (`-r [node:]from:=to`, with `__ns`, `__node` and
//! topic or service names), parameter rules (`-p [node:]name:=yaml`), `--params-file FILE`,
//! `--log-level [logger:=]LEVEL`, the logging switches and `-e/--enclave`. Pure: a params file is
//! read through the reader it is given. An unknown or malformed ROS argument is an error naming it.

use std::path::{Path, PathBuf};

use crate::params::{parse_value, valid_param_name, Overrides};

/// A logging severity, as `--log-level` names it (in any case).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum LogLevel {
    Unset,
    Debug,
    Info,
    Warn,
    Error,
    Fatal,
}

impl LogLevel {
    pub fn parse(s: &str) -> Option<LogLevel> {
        Some(match s.to_ascii_lowercase().as_str() {
            "unset" => LogLevel::Unset,
            "debug" => LogLevel::Debug,
            "info" => LogLevel::Info,
            "warn" | "warning" => LogLevel::Warn,
            "error" => LogLevel::Error,
            "fatal" => LogLevel::Fatal,
            _ => return None,
        })
    }

    /// The `tracing` filter level (tracing has no fatal: error; unset: the default).
    pub fn directive(self) -> Option<&'static str> {
        match self {
            LogLevel::Unset => None,
            LogLevel::Debug => Some("debug"),
            LogLevel::Info => Some("info"),
            LogLevel::Warn => Some("warn"),
            LogLevel::Error | LogLevel::Fatal => Some("error"),
        }
    }
}

/// What a remap rule renames.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RemapTarget {
    /// `__ns:=/new/namespace`
    Namespace,
    /// `__node:=new_name` (also `__name`)
    NodeName,
    /// A topic (`rostopic://` prefix) or service (`rosservice://`) name, or both (no prefix).
    Name { from: String, topics: bool, services: bool },
}

/// `-r [node:]from:=to`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Remap {
    /// Applies only to the node created with this name (before any `__node` remap).
    pub node: Option<String>,
    pub target: RemapTarget,
    pub to: String,
}

/// Every ROS argument of a command line.
#[derive(Debug, Clone, PartialEq)]
pub struct RosArgs {
    /// In command line order; the first matching rule applies (rcl's rule).
    pub remaps: Vec<Remap>,
    /// `-p` rules and `--params-file` contents, merged in command line order.
    pub overrides: Overrides,
    pub params_files: Vec<PathBuf>,
    /// `--log-level LEVEL`: the default level.
    pub log_level: Option<LogLevel>,
    /// `--log-level logger:=LEVEL`.
    pub logger_levels: Vec<(String, LogLevel)>,
    /// `--enable-rosout-logs` (default) / `--disable-rosout-logs`.
    pub rosout_logs: bool,
    /// `--enable-stdout-logs` (default) / `--disable-stdout-logs`: our logs go to stderr, as
    /// rcutils' console output does.
    pub stdout_logs: bool,
    /// `--enable/disable-external-lib-logs`, `--log-config-file`, `--log-file-name`: accepted;
    /// these configure rcl's log files (spdlog), and we write none.
    pub external_lib_logs: bool,
    pub log_config_file: Option<PathBuf>,
    pub log_file_name: Option<String>,
    /// `-e/--enclave`: the SROS2 security enclave (`nash_ros::security` reads it with the
    /// `ROS_SECURITY_*` variables).
    pub enclave: Option<String>,
}

impl Default for RosArgs {
    fn default() -> Self {
        RosArgs {
            remaps: Vec::new(),
            overrides: Overrides::default(),
            params_files: Vec::new(),
            log_level: None,
            logger_levels: Vec::new(),
            rosout_logs: true,
            stdout_logs: true,
            external_lib_logs: true,
            log_config_file: None,
            log_file_name: None,
            enclave: None,
        }
    }
}

/// A bad ROS argument.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("--ros-args: `{arg}`: {reason}")]
pub struct ArgError {
    pub arg: String,
    pub reason: String,
}

fn bad<T>(arg: &str, reason: impl Into<String>) -> Result<T, ArgError> {
    Err(ArgError { arg: arg.to_string(), reason: reason.into() })
}

/// A token of a ROS name: letters, digits and `_`, not starting with a digit.
/// rcl (and ros2-client) refuse `__` inside a name.
pub fn valid_token(t: &str) -> bool {
    !t.is_empty()
        && !t.starts_with(|c: char| c.is_ascii_digit())
        && !t.contains("__")
        && t.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// A fully qualified namespace: `/`, or `/tok/tok...`.
pub fn valid_namespace(ns: &str) -> bool {
    ns == "/" || (ns.starts_with('/') && !ns.ends_with('/') && ns[1..].split('/').all(valid_token))
}

/// A topic or service name as a rule may write it: absolute, relative, or `~` / `~/...`, with
/// `{node}`, `{ns}`, `{namespace}` substitutions.
fn valid_name(s: &str) -> bool {
    let body = if s == "~" {
        return true;
    } else if let Some(r) = s.strip_prefix("~/") {
        r
    } else {
        s.strip_prefix('/').unwrap_or(s)
    };
    !body.is_empty()
        && !body.ends_with('/')
        && body.split('/').all(|t| valid_token(t) || ["{node}", "{ns}", "{namespace}"].contains(&t))
}

/// Splits an rcl rule `[node:]lhs:=rhs` into (node, lhs, rhs). The node prefix is the part
/// before the first `:` of the left side, unless that `:` starts `://`.
fn split_rule(rule: &str) -> Option<(Option<&str>, &str, &str)> {
    let (lhs, rhs) = rule.split_once(":=")?;
    match lhs.find(':') {
        Some(i) if !lhs[i..].starts_with("://") => Some((Some(&lhs[..i]), &lhs[i + 1..], rhs)),
        _ => Some((None, lhs, rhs)),
    }
}

fn parse_remap(arg: &str, rule: &str) -> Result<Remap, ArgError> {
    let Some((node, from, to)) = split_rule(rule) else {
        return bad(arg, format!("the remap rule `{rule}` is not [node:]from:=to"));
    };
    if let Some(n) = node {
        if !valid_token(n) {
            return bad(arg, format!("`{n}` in `{rule}` is not a node name"));
        }
    }
    let target = match from {
        "__ns" => {
            if !valid_namespace(to) {
                return bad(
                    arg,
                    format!("`{to}` is not a fully qualified namespace (such as /g2; tokens of letters, digits and _)"),
                );
            }
            RemapTarget::Namespace
        }
        "__node" | "__name" => {
            if !valid_token(to) {
                return bad(
                    arg,
                    format!("`{to}` is not a node name (letters, digits and _, not starting with a digit)"),
                );
            }
            RemapTarget::NodeName
        }
        _ => {
            let (name, topics, services) = if let Some(n) = from.strip_prefix("rostopic://") {
                (n, true, false)
            } else if let Some(n) = from.strip_prefix("rosservice://") {
                (n, false, true)
            } else {
                (from, true, true)
            };
            if name.starts_with("__") {
                return bad(arg, format!("`{from}` is not a remappable name (the special names are __ns and __node)"));
            }
            if name.contains('*') {
                return bad(arg, "wildcards in remap rules are not supported (nor by rcl)");
            }
            if !valid_name(name) {
                return bad(arg, format!("`{name}` is not a valid topic or service name"));
            }
            if !valid_name(to) || to.contains("://") {
                return bad(arg, format!("`{to}` is not a valid topic or service name"));
            }
            RemapTarget::Name { from: name.to_string(), topics, services }
        }
    };
    Ok(Remap { node: node.map(String::from), target, to: to.to_string() })
}

/// Splits the command line into the program's own arguments and the ROS arguments. `read`
/// reads a `--params-file` (so that this stays pure in tests).
pub fn split_ros_args(
    args: Vec<String>,
    read: &dyn Fn(&Path) -> std::io::Result<String>,
) -> Result<(Vec<String>, RosArgs), ArgError> {
    let mut ours = Vec::new();
    let mut ros = RosArgs::default();
    let mut it = args.into_iter();
    while let Some(a) = it.next() {
        if a != "--ros-args" {
            ours.push(a);
            continue;
        }
        // A block: up to a lone `--` or the end.
        while let Some(a) = it.next() {
            let mut value =
                |what: &str| it.next().ok_or_else(|| ArgError { arg: a.clone(), reason: format!("needs {what}") });
            match a.as_str() {
                "--" => break,
                "--ros-args" => {}
                "-r" | "--remap" => {
                    let rule = value("a remap rule such as __ns:=/g2 or chatter:=talk")?;
                    ros.remaps.push(parse_remap(&a, &rule)?);
                }
                "-p" | "--param" => {
                    let rule = value("a parameter rule such as timeout:=2.0")?;
                    let Some((node, name, v)) = split_rule(&rule) else { return bad(&a, format!("the parameter rule `{rule}` is not [node:]name:=value")) };
                    if let Some(n) = node {
                        if !valid_token(n) && n != "*" && n != "**" {
                            return bad(&a, format!("`{n}` in `{rule}` is not a node name"));
                        }
                    }
                    if !valid_param_name(name) {
                        return bad(&a, format!("`{name}` is not a parameter name (tokens of letters, digits and _, separated by .)"));
                    }
                    let value = parse_value(v).map_err(|e| ArgError { arg: format!("{a} {rule}"), reason: format!("value `{v}`: {}", e.0) })?;
                    ros.overrides.set(node.unwrap_or("/**"), name, value);
                }
                "--params-file" => {
                    let path = PathBuf::from(value("a YAML file of parameters")?);
                    let text = read(&path).map_err(|e| ArgError { arg: format!("--params-file {}", path.display()), reason: format!("cannot read it: {e}") })?;
                    ros.overrides.add_file(&path.display().to_string(), &text).map_err(|e| ArgError { arg: format!("--params-file {}", path.display()), reason: e.0 })?;
                    ros.params_files.push(path);
                }
                "--log-level" => {
                    let spec = value("a level (debug, info, warn, error, fatal, unset) or logger:=level")?;
                    match spec.split_once(":=") {
                        Some((logger, level)) => {
                            let Some(l) = LogLevel::parse(level) else { return bad(&a, format!("`{level}` is not a level (debug, info, warn, error, fatal, unset)")) };
                            if logger.is_empty() || !logger.split('.').all(|t| !t.is_empty() && t.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')) {
                                return bad(&a, format!("`{logger}` is not a logger name (such as nash.player_1 or rustdds)"));
                            }
                            ros.logger_levels.push((logger.to_string(), l));
                        }
                        None => {
                            let Some(l) = LogLevel::parse(&spec) else { return bad(&a, format!("`{spec}` is not a level (debug, info, warn, error, fatal, unset)")) };
                            ros.log_level = Some(l);
                        }
                    }
                }
                "--log-config-file" => ros.log_config_file = Some(PathBuf::from(value("a file")?)),
                "--log-file-name" => ros.log_file_name = Some(value("a file name")?),
                "-e" | "--enclave" => {
                    let e = value("an enclave name such as /nash")?;
                    if !valid_namespace(&e) {
                        return bad(&a, format!("`{e}` is not a fully qualified enclave name (such as /nash)"));
                    }
                    ros.enclave = Some(e);
                }
                "--enable-rosout-logs" => ros.rosout_logs = true,
                "--disable-rosout-logs" => ros.rosout_logs = false,
                "--enable-stdout-logs" => ros.stdout_logs = true,
                "--disable-stdout-logs" => ros.stdout_logs = false,
                "--enable-external-lib-logs" => ros.external_lib_logs = true,
                "--disable-external-lib-logs" => ros.external_lib_logs = false,
                other => {
                    return bad(
                        other,
                        "not a ROS argument (rcl takes -r/--remap, -p/--param, --params-file, --log-level, --log-config-file, --log-file-name, -e/--enclave, \
                         --enable/--disable-rosout-logs, -stdout-logs, -external-lib-logs; end the block with --)",
                    )
                }
            }
        }
    }
    Ok((ours, ros))
}

/// Kinds of names a remap rule may apply to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NameKind {
    Topic,
    Service,
}

/// The ROS arguments as they apply to one node: its namespace and name after remapping, and
/// the topic and service remaps that reach it.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeArgs {
    /// The name the node was created with (node-specific rules match this one).
    pub original_name: String,
    pub namespace: String,
    pub name: String,
    rules: Vec<Remap>,
}

impl RosArgs {
    /// The arguments of the node that the program creates as `name` in `namespace`: the first
    /// matching `__ns` and `__node` rules (node-specific or global), and the name rules that
    /// reach it.
    pub fn for_node(&self, namespace: &str, name: &str) -> NodeArgs {
        let reaches = |r: &&Remap| r.node.as_deref().is_none_or(|n| n == name);
        let ns = self
            .remaps
            .iter()
            .filter(reaches)
            .find(|r| r.target == RemapTarget::Namespace)
            .map_or(namespace.to_string(), |r| r.to.clone());
        let node = self
            .remaps
            .iter()
            .filter(reaches)
            .find(|r| r.target == RemapTarget::NodeName)
            .map_or(name.to_string(), |r| r.to.clone());
        let rules = self
            .remaps
            .iter()
            .filter(reaches)
            .filter(|r| matches!(r.target, RemapTarget::Name { .. }))
            .cloned()
            .collect();
        NodeArgs { original_name: name.to_string(), namespace: ns, name: node, rules }
    }

    /// Was the node name remapped by a rule that is not node-specific (`-r __node:=x`)? Such a
    /// rule would give every node of a process the same name.
    pub fn renames_every_node(&self) -> bool {
        self.remaps.iter().any(|r| r.node.is_none() && r.target == RemapTarget::NodeName)
    }
}

impl NodeArgs {
    /// The fully qualified node name after remapping.
    pub fn fqn(&self) -> String {
        if self.namespace == "/" {
            format!("/{}", self.name)
        } else {
            format!("{}/{}", self.namespace, self.name)
        }
    }

    /// A topic of this node under its remapped name.
    pub fn topic(&self, name: &ros2_client::Name) -> Result<ros2_client::Name, String> {
        let s = self.remap(&name.to_string(), NameKind::Topic);
        ros2_client::Name::parse(&s).map_err(|e| format!("topic {s} (remapped from {name}): {e}"))
    }

    /// Expands a name as rcl does for this node: `~` is the node's fully qualified name,
    /// `{node}` its name, `{ns}`/`{namespace}` its namespace, and a relative name is put under
    /// the namespace.
    pub fn expand(&self, name: &str) -> String {
        let fqn = self.fqn();
        let s = if name == "~" {
            fqn.clone()
        } else if let Some(r) = name.strip_prefix("~/") {
            format!("{fqn}/{r}")
        } else {
            name.to_string()
        };
        let s =
            s.replace("{node}", &self.name).replace("{namespace}", &self.namespace).replace("{ns}", &self.namespace);
        if s.starts_with('/') {
            s
        } else if self.namespace == "/" {
            format!("/{s}")
        } else {
            format!("{}/{s}", self.namespace)
        }
    }

    /// The name a topic or service of this node goes by: the `to` of the first rule whose
    /// expanded `from` equals the expanded name, expanded; else the expanded name.
    pub fn remap(&self, name: &str, kind: NameKind) -> String {
        let expanded = self.expand(name);
        for r in &self.rules {
            if let RemapTarget::Name { from, topics, services } = &r.target {
                let applies = match kind {
                    NameKind::Topic => *topics,
                    NameKind::Service => *services,
                };
                if applies && self.expand(from) == expanded {
                    return self.expand(&r.to);
                }
            }
        }
        expanded
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::Value;

    fn v(s: &str) -> Vec<String> {
        s.split_whitespace().map(String::from).collect()
    }

    fn no_files(p: &Path) -> std::io::Result<String> {
        Err(std::io::Error::new(std::io::ErrorKind::NotFound, format!("{} not found", p.display())))
    }

    fn split(s: &str) -> Result<(Vec<String>, RosArgs), ArgError> {
        split_ros_args(v(s), &no_files)
    }

    #[test]
    fn blocks_and_our_arguments() {
        let (ours, ros) = split("nash_agent --player 2 --ros-args -r __ns:=/other --remap __node:=p2").unwrap();
        assert_eq!(ours, v("nash_agent --player 2"));
        let n = ros.for_node("/nash", "player_2");
        assert_eq!((n.namespace.as_str(), n.name.as_str()), ("/other", "p2"));
        // Two blocks, `--` ends one, our arguments between and after.
        let (ours, ros) =
            split("x --ros-args -r __ns:=/a -- --player 3 --ros-args -p timeout:=2.0 --log-level debug").unwrap();
        assert_eq!(ours, v("x --player 3"));
        assert_eq!(ros.overrides.for_node("/a/x")[0].1, Value::Double(2.0));
        assert_eq!(ros.log_level, Some(LogLevel::Debug));
        // An empty block, and `--ros-args` inside a block.
        assert_eq!(split("x --ros-args --").unwrap().0, v("x"));
        assert!(split("x --ros-args --ros-args -r __ns:=/b").is_ok());
        // A `--` outside a block is the program's.
        assert_eq!(split("x -- --y").unwrap().0, v("x -- --y"));
    }

    #[test]
    fn every_rcl_flag() {
        let (_, r) = split(
            "x --ros-args -p a:=1 --param b:=[1.0,2.0] -p player_1:c:=hi --log-level nash.player_1:=DEBUG --log-level warn \
             --disable-rosout-logs --disable-stdout-logs --disable-external-lib-logs --log-config-file f.conf --log-file-name log -e /nash --enclave /nash/e",
        )
        .unwrap();
        let o = r.overrides.for_node("/player_1");
        assert_eq!(o.iter().map(|x| x.0.as_str()).collect::<Vec<_>>(), ["a", "b", "c"]);
        assert_eq!(o[1].1, Value::DoubleArray(vec![1.0, 2.0]));
        assert_eq!(r.overrides.for_node("/nash/player_1").len(), 2, "`player_1:` is the node /player_1, as in rclcpp");
        assert_eq!(r.logger_levels, vec![("nash.player_1".to_string(), LogLevel::Debug)]);
        assert_eq!(r.log_level, Some(LogLevel::Warn));
        assert!(!r.rosout_logs && !r.stdout_logs && !r.external_lib_logs);
        assert_eq!(r.enclave.as_deref(), Some("/nash/e"));
        let (_, r) = split("x --ros-args --disable-rosout-logs --enable-rosout-logs").unwrap();
        assert!(r.rosout_logs);
    }

    #[test]
    fn bad_arguments_are_named() {
        let e = |s: &str| split(s).unwrap_err();
        assert_eq!(e("x --ros-args --bogus").arg, "--bogus");
        assert_eq!(e("x --ros-args -r").arg, "-r");
        assert!(e("x --ros-args -r chatter").reason.contains("from:=to"));
        assert!(e("x --ros-args -r __ns:=relative").reason.contains("fully qualified"));
        assert!(e("x --ros-args -r __node:=a/b").reason.contains("node name"));
        assert!(e("x --ros-args -r __other:=x").reason.contains("special"));
        assert!(e("x --ros-args -r a*:=b").reason.contains("wildcards"));
        assert!(e("x --ros-args -r 1a:=b").reason.contains("valid"));
        assert!(e("x --ros-args -p timeout").reason.contains("name:=value"));
        assert!(e("x --ros-args -p 1x:=2").reason.contains("parameter name"));
        assert!(e("x --ros-args -p x:=[1,a]").reason.contains("one type"));
        assert!(e("x --ros-args -p x:=").reason.contains("no value"));
        assert!(e("x --ros-args --log-level loud").reason.contains("not a level"));
        assert!(e("x --ros-args --log-level a:=b").reason.contains("not a level"));
        assert!(e("x --ros-args -e relative").reason.contains("enclave"));
        let err = e("x --ros-args --params-file /nonexistent.yaml");
        assert_eq!(err.arg, "--params-file /nonexistent.yaml");
        assert!(err.reason.contains("cannot read"));
        assert!(err.to_string().starts_with("--ros-args: `--params-file /nonexistent.yaml`"));
    }

    #[test]
    fn params_files_are_read_in_order() {
        let read = |p: &Path| -> std::io::Result<String> {
            Ok(match p.to_str().unwrap() {
                "a.yaml" => "/**:\n  ros__parameters:\n    timeout: 1.0\n".to_string(),
                _ => "/**:\n  ros__parameters:\n    timeout: 2.0\n    bad: [1, x]\n".to_string(),
            })
        };
        let (_, r) = split_ros_args(v("x --ros-args --params-file a.yaml -p timeout:=3.0"), &read).unwrap();
        assert_eq!(r.overrides.for_node("/n")[0].1, Value::Double(3.0));
        let (_, r) = split_ros_args(v("x --ros-args -p timeout:=3.0 --params-file a.yaml"), &read).unwrap();
        assert_eq!(r.overrides.for_node("/n")[0].1, Value::Double(1.0));
        assert_eq!(r.params_files, vec![PathBuf::from("a.yaml")]);
        let e = split_ros_args(v("x --ros-args --params-file b.yaml"), &read).unwrap_err();
        assert!(e.reason.contains("b.yaml: line 4"), "{e}");
    }

    #[test]
    fn remapping_names_as_rcl_does() {
        let (_, r) = split(
            "x --ros-args -r player_1:__ns:=/solo -r __ns:=/g2 -r coordinator:__node:=boss -r status:=/mon/status \
             -r ~/control:=ctl -r rostopic://join:=/j -r rosservice://~/get_parameters:=gp -r player_2:/g2/player_2/estimates:=/e2",
        )
        .unwrap();
        let p1 = r.for_node("/nash", "player_1");
        assert_eq!(p1.fqn(), "/solo/player_1");
        let c = r.for_node("/nash", "coordinator");
        assert_eq!(c.fqn(), "/g2/boss");
        assert_eq!(c.remap("/g2/status", NameKind::Topic), "/mon/status");
        assert_eq!(c.remap("/g2/status", NameKind::Service), "/mon/status");
        assert_eq!(c.remap("/g2/join", NameKind::Topic), "/j");
        assert_eq!(c.remap("/g2/join", NameKind::Service), "/g2/join");
        assert_eq!(c.remap("/g2/boss/get_parameters", NameKind::Service), "/g2/gp");
        assert_eq!(c.remap("/g2/boss/get_parameters", NameKind::Topic), "/g2/boss/get_parameters");
        // `~/control` of player_1 is /solo/player_1/control; its replacement is relative to the namespace.
        assert_eq!(p1.remap("/solo/player_1/control", NameKind::Topic), "/solo/ctl");
        let p2 = r.for_node("/nash", "player_2");
        assert_eq!(p2.remap("/g2/player_2/estimates", NameKind::Topic), "/e2");
        assert_eq!(p1.remap("/g2/player_2/estimates", NameKind::Topic), "/g2/player_2/estimates");
        assert_eq!(p2.expand("{node}/x"), "/g2/player_2/x");
        assert!(r.for_node("/nash", "player_3").fqn() == "/g2/player_3");
        assert!(!r.renames_every_node());
        // The first matching rule wins.
        let (_, r) = split("x --ros-args -r /a:=/b -r /a:=/c").unwrap();
        assert_eq!(r.for_node("/", "n").remap("/a", NameKind::Topic), "/b");
    }
}
