#!/usr/bin/env bash
# The message catalogs of every participant-facing text (app/i18n; docs/study.md "Languages").
#   bash scripts/i18n.sh extract      app/i18n/messages.pot from the code, templates and game JS
#   bash scripts/i18n.sh update       extract, then merge the template into every catalog
#   bash scripts/i18n.sh init LANG    extract, then start the catalog of a new language
#   bash scripts/i18n.sh check        compile every catalog (as the server does), reporting errors
# The server compiles each catalog in memory when it first needs it: no .mo file is written.
set -euo pipefail
cd "$(dirname "$0")/.."
pybabel=.venv/bin/pybabel
pot=app/i18n/messages.pot
locales=app/i18n/locale

extract() {
  # N_() marks a text, Message() builds one with fields, translate(language, text) translates;
  # the templates' {% trans %} and _() are gettext/ngettext calls to the extractor; the game
  # page's script calls _() (static/js/i18n.js)
  "$pybabel" extract -F babel.cfg -o "$pot" --add-location=file --sort-by-file \
    --project=SARTrust --copyright-holder="the SARTrust authors" \
    -k N_ -k Message -k translate:2 -k translate_plural:2,3 .
}

case "${1:-}" in
  extract) extract ;;
  update) extract; "$pybabel" update -i "$pot" -d "$locales" --no-fuzzy-matching --ignore-obsolete ;;
  init)
    [ -n "${2:-}" ] || { echo "usage: bash scripts/i18n.sh init LANG" >&2; exit 2; }
    extract; "$pybabel" init -i "$pot" -d "$locales" -l "$2" ;;
  check)
    for po in "$locales"/*/LC_MESSAGES/messages.po; do
      "$pybabel" compile --statistics -i "$po" -o /dev/null -l "$(basename "$(dirname "$(dirname "$po")")")"
    done ;;
  *) echo "usage: bash scripts/i18n.sh extract | update | init LANG | check" >&2; exit 2 ;;
esac
