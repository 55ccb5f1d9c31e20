#!/usr/bin/env bash
# A new user's first contact, on a fresh Debian bookworm: makes a minimal bookworm root with
# mmdebstrap, copies this checkout (tracked and untracked-but-not-ignored files) and ../shared into
# it, runs the README's two commands inside (chroot), and prints what setup installed and the test
# summary. Exit status: non-zero when either command failed.
#   scripts/fresh-check.sh                 a new root under /var/tmp, removed afterwards
#   scripts/fresh-check.sh --keep          keep the root (its path is printed) for a look inside
#   MOCHA_FRESH_MIRROR=URL scripts/fresh-check.sh   another Debian mirror (default deb.debian.org)
# Needs root (or sudo) for mmdebstrap and chroot and about 6 GB of disk; on 2 cores it took 9 min
# (the packages, the build, the tests). Installs mmdebstrap on this machine if it is missing.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
keep=0
[ "${1:-}" = --keep ] && keep=1
if [ "$(id -u)" -ne 0 ]; then
  exec sudo -E "$0" "$@"
fi
mirror=${MOCHA_FRESH_MIRROR:-http://deb.debian.org/debian}
security=${MOCHA_FRESH_SECURITY:-http://deb.debian.org/debian-security}
"$here/scripts/install-packages.sh" mmdebstrap

root=$(mktemp -d /var/tmp/mocha-fresh.XXXXXX)
mounted=()
cleanup() {
  for ((i = ${#mounted[@]} - 1; i >= 0; i--)); do umount -l "${mounted[$i]}" 2>/dev/null || true; done
  if [ "$keep" = 1 ]; then echo "fresh-check: root kept at $root"; else rm -rf --one-file-system "$root"; fi
}
trap cleanup EXIT

echo "fresh-check: making a bookworm root in $root"
t0=$(date +%s)
mmdebstrap --variant=apt --quiet bookworm "$root" \
  "deb $mirror bookworm main" "deb $mirror bookworm-updates main" "deb $security bookworm-security main"
chroot "$root" dpkg-query -W -f='${Package}\n' | sort >"$root/.packages-before"

# The checkout and ../shared side by side, as a clean clone sits beside the shared folder.
mkdir -p "$root/work/main" "$root/work/shared"
(cd "$here" && git ls-files -z --cached --others --exclude-standard | xargs -0 -r tar -cf - --no-recursion --) |
  tar -xf - -C "$root/work/main"
if [ -d "$here/../shared" ]; then cp -a "$here/../shared/." "$root/work/shared/"; fi
cp /etc/resolv.conf "$root/etc/resolv.conf" 2>/dev/null || true
# The network's own trust: certificates this machine adds locally (a proxy that re-signs TLS)
# are trusted inside too, for npm (a user's machine already trusts its network).
cat /usr/local/share/ca-certificates/*.crt >"$root/etc/fresh-check-extra-ca.crt" 2>/dev/null || true
for m in proc sys dev dev/pts; do
  mkdir -p "$root/$m"
  mount --bind "/$m" "$root/$m"
  mounted+=("$root/$m")
done

run_inside() {
  chroot "$root" /usr/bin/env -i HOME=/root PATH=/usr/sbin:/usr/bin:/sbin:/bin LANG=C.UTF-8 TERM=dumb \
    NODE_EXTRA_CA_CERTS=/etc/fresh-check-extra-ca.crt \
    bash -c "cd /work/main && $1"
}
status=0
echo "fresh-check: scripts/setup.sh"
run_inside scripts/setup.sh >"$root/.setup.log" 2>&1 || status=$?
chroot "$root" dpkg-query -W -f='${Package}\n' | sort >"$root/.packages-after"
installed=$(comm -13 "$root/.packages-before" "$root/.packages-after")
echo "fresh-check: setup installed $(echo "$installed" | grep -c .) packages:"
echo "$installed" | tr '\n' ' ' | fold -s -w 100 | sed 's/^/  /'
echo
grep -E "CMake Warning|mocha: " "$root/.setup.log" | sed 's/^/  setup: /' || true
if [ "$status" -ne 0 ]; then
  echo "fresh-check: scripts/setup.sh FAILED (exit $status); its last lines:"
  tail -n 40 "$root/.setup.log"
  exit "$status"
fi
echo "fresh-check: scripts/test.sh"
run_inside scripts/test.sh >"$root/.test.log" 2>&1 || status=$?
grep -E "tests passed|tests failed|Total Test time|\(Failed\)|\(Skipped\)|\*\*\*Timeout|\(SEGFAULT\)|Not Run" "$root/.test.log" | sed 's/^/  /' || true
if [ "$status" -ne 0 ]; then
  echo "fresh-check: scripts/test.sh FAILED (exit $status); the failing tests' output:"
  grep -B2 -A30 "\*\*\*Failed\|Failure" "$root/.test.log" | head -n 150
fi
echo "fresh-check: $( [ "$status" -eq 0 ] && echo passed || echo FAILED ) in $(( ($(date +%s) - t0) / 60 )) min"
exit "$status"
