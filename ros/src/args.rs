//! `--ros-args` command-line conventions of `ros2 run`, so launch files and operators can
//! configure a `ppt node` exactly like any ROS 2 node.

use std::path::PathBuf;

use crate::RosError;

/// One `-r [node:]from:=to` rule.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Remap {
    /// Only applies to the node of this base name, when given (`node:from:=to`).
    pub node: Option<String>,
    /// Name to replace (before resolution, e.g. `/detections` or `detections`).
    pub from: String,
    /// Replacement.
    pub to: String,
}

/// Everything `--ros-args` sections said, plus the arguments outside them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RosArgs {
    /// Topic remaps in command-line order.
    pub remaps: Vec<Remap>,
    /// `-r __node:=name`.
    pub node_name: Option<String>,
    /// `-r __ns:=/ns`.
    pub namespace: Option<String>,
    /// `-p name:=value`, the value as YAML text, in command-line order.
    pub params: Vec<(String, String)>,
    /// `--params-file FILE`, in command-line order.
    pub params_files: Vec<PathBuf>,
    /// `--log-level LEVEL` (applies to the node's own logger).
    pub log_level: Option<String>,
    /// `--disable-rosout-logs`.
    pub disable_rosout: bool,
    /// Arguments that were not inside a `--ros-args` section.
    pub rest: Vec<String>,
}

fn split_assign<'a>(arg: &'a str, flag: &str) -> Result<(&'a str, &'a str), RosError> {
    arg.split_once(":=")
        .filter(|(k, _)| !k.is_empty())
        .ok_or_else(|| RosError::Args {
            arg: arg.to_string(),
            reason: format!("{flag} expects NAME:=VALUE"),
        })
}

impl RosArgs {
    /// Parses a command line (program name excluded). A section starts at `--ros-args` and
    /// ends at `--` or at the end; there may be several.
    pub fn parse<I, S>(args: I) -> Result<Self, RosError>
    where
        I: IntoIterator<Item = S>,
        S: Into<String>,
    {
        let mut out = Self::default();
        let mut it = args.into_iter().map(Into::into);
        let mut in_ros = false;
        while let Some(arg) = it.next() {
            if arg == "--ros-args" {
                in_ros = true;
                continue;
            }
            if !in_ros {
                out.rest.push(arg);
                continue;
            }
            let mut value = |flag: &str| {
                it.next().ok_or_else(|| RosError::Args {
                    arg: flag.to_string(),
                    reason: "missing value".into(),
                })
            };
            match arg.as_str() {
                "--" => in_ros = false,
                "-r" | "--remap" => {
                    let rule = value(&arg)?;
                    out.add_remap(&rule)?;
                }
                "-p" | "--param" => {
                    let p = value(&arg)?;
                    let (k, v) = split_assign(&p, "-p")?;
                    out.params.push((k.to_string(), v.to_string()));
                }
                "--params-file" => out.params_files.push(PathBuf::from(value(&arg)?)),
                "--log-level" => out.log_level = Some(value(&arg)?),
                "-e" | "--enclave" => {
                    value(&arg)?;
                }
                "--disable-rosout-logs" => out.disable_rosout = true,
                "--enable-rosout-logs"
                | "--enable-stdout-logs"
                | "--disable-stdout-logs"
                | "--enable-external-lib-logs"
                | "--disable-external-lib-logs" => {}
                other => {
                    return Err(RosError::Args {
                        arg: other.to_string(),
                        reason: "unknown argument inside --ros-args".into(),
                    })
                }
            }
        }
        Ok(out)
    }

    fn add_remap(&mut self, rule: &str) -> Result<(), RosError> {
        let (lhs, to) = split_assign(rule, "-r")?;
        // `node:from` restricts the rule to one node; `:` never appears in a ROS name.
        let (node, from) = match lhs.split_once(':') {
            Some((n, f)) => (Some(n.to_string()), f),
            None => (None, lhs),
        };
        match from {
            "__node" | "__name" => self.node_name = Some(to.to_string()),
            "__ns" => self.namespace = Some(to.to_string()),
            _ => self.remaps.push(Remap {
                node,
                from: from.to_string(),
                to: to.to_string(),
            }),
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_kind_of_argument() {
        let a = RosArgs::parse([
            "extra",
            "--ros-args",
            "-r",
            "/detections:=/perception/objects",
            "-r",
            "tracker:tracks:=/out/tracks",
            "-r",
            "__node:=my_tracker",
            "-r",
            "__ns:=/robot",
            "-p",
            "qos_depth:=50",
            "--param",
            "inputs:=[/a, /b]",
            "--params-file",
            "/tmp/p.yaml",
            "--log-level",
            "debug",
            "--",
            "tail",
        ])
        .unwrap();
        assert_eq!(a.rest, vec!["extra", "tail"]);
        assert_eq!(a.node_name.as_deref(), Some("my_tracker"));
        assert_eq!(a.namespace.as_deref(), Some("/robot"));
        assert_eq!(
            a.remaps,
            vec![
                Remap {
                    node: None,
                    from: "/detections".into(),
                    to: "/perception/objects".into()
                },
                Remap {
                    node: Some("tracker".into()),
                    from: "tracks".into(),
                    to: "/out/tracks".into()
                },
            ]
        );
        assert_eq!(
            a.params,
            vec![
                ("qos_depth".to_string(), "50".to_string()),
                ("inputs".to_string(), "[/a, /b]".to_string())
            ]
        );
        assert_eq!(a.params_files, vec![PathBuf::from("/tmp/p.yaml")]);
        assert_eq!(a.log_level.as_deref(), Some("debug"));
    }

    #[test]
    fn rejects_malformed_arguments() {
        for bad in [
            vec!["--ros-args", "-r", "no_assignment"],
            vec!["--ros-args", "-p"],
            vec!["--ros-args", "--bogus"],
            vec!["--ros-args", "-p", ":=3"],
        ] {
            assert!(RosArgs::parse(bad.clone()).is_err(), "{bad:?}");
        }
        // Outside --ros-args everything is passed through.
        let a = RosArgs::parse(["-r", "x"]).unwrap();
        assert_eq!(a.rest, vec!["-r", "x"]);
    }
}
