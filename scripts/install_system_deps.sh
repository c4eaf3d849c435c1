#!/usr/bin/env bash
# Installs Mesa's EGL and OSMesa libraries (software OpenGL for offscreen rendering)
# when they are missing and we are root with apt-get.  Otherwise it says what is
# missing; the render tests then skip with that reason.
set -u
have() { ldconfig -p 2>/dev/null | grep -q "$1"; }
missing=()
have 'libEGL.so.1'      || missing+=(libegl1)
have 'libEGL_mesa.so.0' || missing+=(libegl-mesa0)
have 'libGL.so.1'       || missing+=(libgl1)
have 'libOSMesa.so'     || missing+=(libosmesa6)
ls /usr/lib/*/dri/swrast_dri.so /usr/lib/*/dri/*_dri.so >/dev/null 2>&1 || have 'libgallium' || missing+=(libgl1-mesa-dri)
[ ${#missing[@]} -eq 0 ] && exit 0
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
  echo "installing offscreen GL libraries: ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  (apt-get update -qq && apt-get install -y -qq --no-install-recommends "${missing[@]}" libgl1-mesa-dri >/dev/null) \
    || echo "warning: apt-get could not install ${missing[*]}; render tests will skip" >&2
else
  echo "note: offscreen GL libraries missing (${missing[*]}); install them with apt-get, or render tests skip" >&2
fi
exit 0
