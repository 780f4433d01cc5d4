"""What a browser that passed the admission check sends (the check page's device report of a
laptop), for tests that post the study's forms without running its page script."""

from app.bots.participant import LAPTOP

#: the device report of a laptop with a 20 ms round trip
LAPTOP_REPORT = {**LAPTOP, "adm_rtt": "20"}
#: the consent form of an admitted visitor who agrees
AGREE = {"agree": "yes", **LAPTOP_REPORT}


def through_check(client, r):
    """The page after the admission check of a visit's first page `r` (the consent page): the
    check page's form posted with a laptop's report, as its script does; other pages as they
    are. `client` is an httpx or Starlette test client."""
    import re

    if 'data-page-kind="admission"' not in r.text:
        return r
    action = re.search(r'<form method="post" action="([^"]+)"', r.text).group(1)
    return client.post(action.replace("&amp;", "&"), data={"step": "check", **LAPTOP_REPORT})
