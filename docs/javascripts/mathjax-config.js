// MathJax 3 for pymdownx.arithmatex (generic mode): typeset the spans and blocks it marks,
// nothing else; the script itself is served from this site (docs/hooks.py copies it from the
// django-static-mathjax package of the docs extra), never fetched from elsewhere.
window.MathJax = {
  tex: {
    inlineMath: [["\\(", "\\)"]],
    displayMath: [["\\[", "\\]"]],
    processEscapes: true,
    processEnvironments: true
  },
  options: {
    ignoreHtmlClass: ".*|",
    processHtmlClass: "arithmatex"
  },
  svg: { fontCache: "global" }
};
