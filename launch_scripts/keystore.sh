#!/usr/bin/env bash
# Makes a DDS-Security keystore in the SROS2 layout (what `ros2 security create_keystore` and
# `create_enclave` make), with openssl only: one CA, the governance, and one enclave per node of a
# run of SCENARIO, each with permissions for exactly the topics that node uses.
#
#   launch_scripts/keystore.sh KEYSTORE SCENARIO.yaml|NAME [--namespace NS] [--enclave-for-players] [--force]
#
#   --namespace NS          the run's namespace (default /nash; the `-r __ns:=NS` of the nodes)
#   --enclave-for-players   also make NS/players, for one process hosting several players
#                           (`nash_agent --player 1-5`): the union of the players' permissions
#   --force                 replace the public/, private/ and enclaves/ of an existing keystore
#                           (a new CA: enclaves made before stop working)
#
# Enclaves: NS/coordinator and NS/player_<i>, i = 1..N (N and the graph from the scenario).
# docs/security-keystore.md describes the layout, what each enclave may do, several hosts.
set -euo pipefail
prog="keystore.sh"
here="$(cd "$(dirname "$0")" && pwd)"
die() { echo "$prog: $*" >&2; exit 1; }
usage() { sed -n '2,15p' "$0" | sed 's/^# \{0,1\}//'; }
bad_usage() { echo "$prog: $*" >&2; echo "usage: $prog KEYSTORE SCENARIO [--namespace NS] [--enclave-for-players] [--force]" >&2; exit 2; }

keystore="" scenario="" namespace="/nash" union=0 force=0
while [ $# -gt 0 ]; do
  case "$1" in
    --namespace) [ $# -ge 2 ] || bad_usage "--namespace needs a namespace such as /nash"; namespace="$2"; shift 2 ;;
    --namespace=*) namespace="${1#--namespace=}"; shift ;;
    --enclave-for-players) union=1; shift ;;
    --force) force=1; shift ;;
    -h|--help) usage; exit 0 ;;
    -*) bad_usage "unknown option $1" ;;
    *)
      if [ -z "$keystore" ]; then keystore="$1"
      elif [ -z "$scenario" ]; then scenario="$1"
      else bad_usage "one KEYSTORE and one SCENARIO, got also \`$1\`"; fi
      shift ;;
  esac
done
[ -n "$keystore" ] && [ -n "$scenario" ] || bad_usage "KEYSTORE and SCENARIO are required"
# A keystore holds private keys: say so when it is written inside a git work tree and git would
# not ignore it (the repository's .gitignore ignores ks/ and keystore/ at its root).
ks_parent=$(dirname -- "$keystore")
if [ -d "$ks_parent" ] && git -C "$ks_parent" rev-parse --is-inside-work-tree >/dev/null 2>&1 \
  && ! git -C "$ks_parent" check-ignore -q -- "$(cd "$ks_parent" && pwd)/$(basename -- "$keystore")/"; then
  echo "$prog: warning: $keystore is inside a git work tree and not ignored: it will hold private keys; add it to .gitignore (or make it elsewhere)" >&2
fi
command -v openssl >/dev/null || die "openssl not found"
date -u -d "Jan  1 00:00:00 2030 GMT" +%s >/dev/null 2>&1 || die "needs GNU date (coreutils) to convert certificate dates"

# --- the namespace, as nash_msgs::Names::new accepts it ---------------------------------------
ns="$namespace"
while [ "${#ns}" -gt 1 ] && [ "${ns%/}" != "$ns" ]; do ns="${ns%/}"; done
[ -n "$ns" ] || ns="/"
case "$ns" in /*) ;; *) die "--namespace \`$namespace\` must be absolute (start with /)" ;; esac
if [ "$ns" != "/" ]; then
  IFS=/ read -r -a tokens <<<"${ns#/}"
  for t in "${tokens[@]}"; do
    [[ "$t" =~ ^[A-Za-z_][A-Za-z0-9_]*$ ]] || die "--namespace \`$namespace\` is not a valid ROS 2 namespace (tokens of letters, digits and _, not starting with a digit)"
  done
fi
# The fully qualified name of `name` in the namespace.
fq() { if [ "$ns" = "/" ]; then echo "/$1"; else echo "$ns/$1"; fi; }

# --- the scenario: N, and each player's neighbours in the graph -------------------------------
if [ ! -f "$scenario" ] && [ -f "$here/scenarios/$scenario.yaml" ]; then scenario="$here/scenarios/$scenario.yaml"; fi
[ -f "$scenario" ] || die "no scenario file \`$scenario\` (nor a shipped scenario of that name in $here/scenarios/)"
[ -r "$scenario" ] || die "$scenario: cannot read it"
players_line=$(grep -E '^players:' "$scenario" | head -n 1 || true)
[ -n "$players_line" ] || die "$scenario: no top-level \`players: N\` line; not a scenario (docs/scenarios.md)"
n=$(sed -E 's/^players:[[:space:]]*//; s/[[:space:]]*(#.*)?$//' <<<"$players_line")
[[ "$n" =~ ^[0-9]+$ ]] || die "$scenario: field \`players\`: \`$n\` is not a whole number"
n=$((10#$n))
[ "$n" -ge 2 ] && [ "$n" -le 1000 ] || die "$scenario: field \`players\`: $n is out of range (2..=1000)"

# The graph section: from `graph:` to the next top-level key, comments removed, on one line.
grep -qE '^graph:' "$scenario" || die "$scenario: no top-level \`graph:\` section (graph.edges is required)"
graph_text=$(awk '
  /^graph:/ { g = 1; sub(/^graph:/, ""); print; next }
  g && /^[^[:space:]#]/ { g = 0 }
  g { print }' "$scenario" | sed 's/#.*//' | tr '\n' ' ')
# Every edge is `[i, j]` or `{between: [i, j], a: w}`: the integer pairs in brackets.
edges=$(grep -oE '\[[[:space:]]*-?[0-9]+[[:space:]]*,[[:space:]]*-?[0-9]+[[:space:]]*\]' <<<"$graph_text" | tr -d '[] ' || true)
declare -A nbrs=()
graph_note="neighbours from graph.edges"
if [ -z "$edges" ]; then
  echo "$prog: warning: $scenario: no \`[i, j]\` edges found in graph.edges (a YAML form this script does not read?); each player may read every other player's estimates" >&2
  graph_note="graph not read: every player may read all estimates"
  for ((i = 1; i <= n; i++)); do
    for ((j = 1; j <= n; j++)); do [ "$i" = "$j" ] || nbrs[$i]+=" $j"; done
  done
else
  while IFS=, read -r a b; do
    [[ "$a" =~ ^[0-9]+$ && "$b" =~ ^[0-9]+$ ]] || die "$scenario: field \`graph.edges\`: edge [$a, $b]: players are 1..=$n"
    a=$((10#$a)) b=$((10#$b))
    [ "$a" -ge 1 ] && [ "$a" -le "$n" ] && [ "$b" -ge 1 ] && [ "$b" -le "$n" ] \
      || die "$scenario: field \`graph.edges\`: edge [$a, $b]: players are 1..=$n"
    [ "$a" != "$b" ] || die "$scenario: field \`graph.edges\`: edge [$a, $b] joins a player to itself"
    nbrs[$a]+=" $b"
    nbrs[$b]+=" $a"
  done <<<"$edges"
  for ((i = 1; i <= n; i++)); do
    [ -n "${nbrs[$i]:-}" ] || die "$scenario: field \`graph.edges\`: player $i has no neighbour (the graph must be connected)"
  done
fi
neighbours() { tr ' ' '\n' <<<"${nbrs[$1]}" | grep . | sort -n -u; }

# --- the keystore directory ------------------------------------------------------------------
keystore="${keystore%/}"
[ -n "$keystore" ] || die "KEYSTORE \`/\`? no"
if [ -e "$keystore" ] && [ ! -d "$keystore" ]; then die "$keystore exists and is not a directory"; fi
if [ -d "$keystore" ] && [ -n "$(ls -A "$keystore")" ]; then
  [ "$force" = 1 ] || die "$keystore exists and is not empty; refusing to overwrite it (--force replaces its public/, private/ and enclaves/: a new CA)"
  other=$(ls -A "$keystore" | grep -vxE 'public|private|enclaves' || true)
  [ -z "$other" ] || die "$keystore holds more than a keystore ($(echo $other)); refusing --force there"
fi
parent=$(dirname "$keystore")
mkdir -p "$parent"
work=$(mktemp -d "$parent/.keystore.XXXXXX")
trap 'rm -rf "$work"' EXIT
ks="$work/ks" tmp="$work/tmp"
mkdir -p "$ks/public" "$ks/private" "$ks/enclaves" "$tmp"
chmod 700 "$ks/private"

# Quiet openssl: its output only when it fails.
ossl() { local out; out=$(openssl "$@" 2>&1) || { echo "$out" >&2; die "openssl $1 failed"; }; }
new_key() { (umask 077; ossl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:prime256v1 -pkeyopt ec_param_enc:named_curve -out "$1"); chmod 600 "$1"; }
serial() { local s; s=$(openssl rand -hex 16); echo "0x$(( 16#${s:0:1} % 7 + 1 ))${s:1}"; }
# A request config with subject CN=$1 as a UTF8String (what RustDDS compares the grant's to).
req_conf() {
  cat <<EOF
[req]
prompt = no
utf8 = yes
string_mask = utf8only
distinguished_name = dn
[dn]
CN = $1
[ca_ext]
basicConstraints = critical, CA:true, pathlen:1
subjectKeyIdentifier = hash
authorityKeyIdentifier = keyid:always
[leaf_ext]
basicConstraints = CA:false
subjectKeyIdentifier = hash
authorityKeyIdentifier = keyid, issuer
EOF
}
# S/MIME multipart/signed, text mode, SHA-256, signer certificate included: as SROS2 signs.
sign() { ossl smime -sign -text -md sha256 -in "$1" -out "$2" -signer "$ks/public/permissions_ca.cert.pem" -inkey "$ks/private/permissions_ca.key.pem"; }
iso_date() { date -u -d "$1" +%Y-%m-%dT%H:%M:%SZ; }

# --- the CA: identity CA and permissions CA in one, as SROS2 does -----------------------------
new_key "$ks/private/ca.key.pem"
req_conf "nashCA" >"$tmp/ca.cnf"
ossl req -new -x509 -config "$tmp/ca.cnf" -extensions ca_ext -key "$ks/private/ca.key.pem" -sha256 -days 3650 \
  -set_serial "$(serial)" -out "$ks/public/ca.cert.pem"
for f in identity_ca permissions_ca; do
  ln -s ca.cert.pem "$ks/public/$f.cert.pem"
  ln -s ca.key.pem "$ks/private/$f.key.pem"
done

# --- the governance (SROS2's default, for every domain) ---------------------------------------
cat >"$ks/enclaves/governance.xml" <<'EOF'
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains>
        <id_range>
          <min>0</min>
          <max>232</max>
        </id_range>
      </domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>SIGN</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>ENCRYPT</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
EOF
sign "$ks/enclaves/governance.xml" "$ks/enclaves/governance.p7s"

# --- what each node publishes and subscribes (DDS topic names, ROS 2 mangling) ----------------
services="describe_parameters get_parameters get_parameter_types list_parameters set_parameters set_parameters_atomically"
# Every node: /rosout, /parameter_events, ros2-client's graph topic, and its own parameter services.
node_pub() { printf '%s\n' rt/rosout rt/parameter_events ros_discovery_info; for s in $services; do echo "rr$1/${s}Reply"; done; }
node_sub() { echo ros_discovery_info; for s in $services; do echo "rq$1/${s}Request"; done; }
player_pub() {
  local p; p=$(fq "player_$1")
  printf '%s\n' "rt$p/estimates" "rt$p/control" "rt$p/report" "rt$(fq join)"
  node_pub "$p"
}
player_sub() {
  local p j; p=$(fq "player_$1")
  printf '%s\n' "rt$p/measured_action" "rt$(fq status)"
  for j in $(neighbours "$1"); do echo "rt$(fq "player_$j")/estimates"; done
  node_sub "$p"
}
coordinator_pub() {
  local i
  for ((i = 1; i <= n; i++)); do echo "rt$(fq "player_$i")/measured_action"; done
  printf '%s\n' "rt$(fq status)" rt/clock
  node_pub "$(fq coordinator)"
}
coordinator_sub() {
  local i p
  for ((i = 1; i <= n; i++)); do
    p=$(fq "player_$i")
    printf '%s\n' "rt$p/control" "rt$p/report" "rt$p/estimates"
  done
  echo "rt$(fq join)"
  node_sub "$(fq coordinator)"
}
players_pub() { local i; for ((i = 1; i <= n; i++)); do player_pub "$i"; done | awk '!seen[$0]++'; }
players_sub() { local i; for ((i = 1; i <= n; i++)); do player_sub "$i"; done | awk '!seen[$0]++'; }

topics_xml() { # indent, then one <topic> per line of stdin
  while IFS= read -r t; do echo "            <topic>$t</topic>"; done
}

# make_enclave ENCLAVE PUB_FUNCTION SUB_FUNCTION [ARG]
enclaves=()
make_enclave() {
  local enclave="$1" pubf="$2" subf="$3" arg="${4:-}" dir
  dir="$ks/enclaves/${enclave#/}"
  mkdir -p "$dir"
  # Copies, not SROS2's symlinks: an enclave directory is all a host needs.
  cp "$ks/public/ca.cert.pem" "$dir/identity_ca.cert.pem"
  cp "$ks/public/ca.cert.pem" "$dir/permissions_ca.cert.pem"
  cp "$ks/enclaves/governance.p7s" "$dir/governance.p7s"
  new_key "$dir/key.pem"
  req_conf "$enclave" >"$tmp/leaf.cnf"
  ossl req -new -config "$tmp/leaf.cnf" -key "$dir/key.pem" -out "$tmp/leaf.csr"
  ossl x509 -req -in "$tmp/leaf.csr" -CA "$ks/public/ca.cert.pem" -CAkey "$ks/private/ca.key.pem" -sha256 -days 3650 \
    -set_serial "$(serial)" -extfile "$tmp/leaf.cnf" -extensions leaf_ext -out "$dir/cert.pem"
  local from to
  from=$(iso_date "$(openssl x509 -in "$dir/cert.pem" -noout -startdate | cut -d= -f2)")
  to=$(iso_date "$(openssl x509 -in "$dir/cert.pem" -noout -enddate | cut -d= -f2)")
  {
    cat <<EOF
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="$enclave">
      <subject_name>CN=$enclave</subject_name>
      <validity>
        <not_before>$from</not_before>
        <not_after>$to</not_after>
      </validity>
      <allow_rule>
        <domains>
          <id_range>
            <min>0</min>
            <max>232</max>
          </id_range>
        </domains>
        <publish>
          <topics>
EOF
    $pubf $arg | topics_xml
    cat <<EOF
          </topics>
        </publish>
        <subscribe>
          <topics>
EOF
    $subf $arg | topics_xml
    cat <<EOF
          </topics>
        </subscribe>
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
EOF
  } >"$dir/permissions.xml"
  sign "$dir/permissions.xml" "$dir/permissions.p7s"
  enclaves+=("$enclave")
}

make_enclave "$(fq coordinator)" coordinator_pub coordinator_sub
for ((i = 1; i <= n; i++)); do make_enclave "$(fq "player_$i")" player_pub player_sub "$i"; done
[ "$union" = 0 ] || make_enclave "$(fq players)" players_pub players_sub

# --- check what was made, as a participant's peers will --------------------------------------
for e in "${enclaves[@]}"; do
  d="$ks/enclaves/${e#/}"
  ossl verify -CAfile "$d/identity_ca.cert.pem" "$d/cert.pem"
  for doc in governance permissions; do
    ossl smime -verify -in "$d/$doc.p7s" -CAfile "$d/permissions_ca.cert.pem" -out /dev/null
  done
  subject=$(openssl x509 -in "$d/cert.pem" -noout -subject -nameopt RFC2253 | sed 's/^subject=//')
  [ "$subject" = "CN=$e" ] || die "$e: the certificate's subject is \`$subject\`, not CN=$e"
done

# --- into place ------------------------------------------------------------------------------
if [ -d "$keystore" ]; then
  rm -rf "$keystore/public" "$keystore/private" "$keystore/enclaves"
  mv "$ks/public" "$ks/private" "$ks/enclaves" "$keystore/"
else
  mv "$ks" "$keystore"
fi
chmod 700 "$keystore/private"

extra=""
[ "$union" = 0 ] || extra=", $(fq players) (all players)"
echo "$prog: $keystore: CA, governance and $(( ${#enclaves[@]} )) enclaves ($(fq coordinator), $(fq player_1)..player_$n$extra) for $(basename "$scenario") (N = $n, $graph_note)"
