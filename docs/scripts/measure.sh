# Helpers the measurement scripts in docs/scripts source: the CPU a
# process has used, as % of one core over a window, the machine's line
# for a results table, and a Zenoh client configuration of one router.

# utime + stime of process $1, in clock ticks.
cpu_ticks() { awk '{print $14 + $15}' "/proc/$1/stat"; }

# % of one core between two cpu_ticks readings $1 and $2 taken $3 seconds apart.
cpu_pct() { printf '%.1f' "$(echo "100 * ($2 - $1) / $(getconf CLK_TCK) / $3" | bc -l)"; }

# The CPU model and whether it has AVX-512, as every figure must say.
# (family and model too: "AMD EPYC" alone names several generations).
cpu_line() {
  local family model
  family=$(awk -F': ' '/^cpu family/ {print $2; exit}' /proc/cpuinfo)
  model=$(awk -F': ' '/^model[[:space:]]*:/ {print $2; exit}' /proc/cpuinfo)
  echo "CPU: $(lscpu | sed -n 's/^Model name: *//p') (family $family, model $model), AVX-512: $(grep -q avx512f /proc/cpuinfo && echo yes || echo no)"
}

# Writes to $1 a Zenoh client configuration of the router on 127.0.0.1:$2
# (clients of one router are routed to each other; peers that connect to it are not).
client_config() {
  cat >"$1" <<JSON
{ "mode": "client", "connect": { "endpoints": ["tcp/127.0.0.1:$2"], "exit_on_failure": false, "timeout_ms": -1 },
  "scouting": { "multicast": { "enabled": false } } }
JSON
}
