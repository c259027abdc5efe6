window.rigidsegErrors = [];
function rigidsegReport(msg) {
  window.rigidsegErrors.push(String(msg));
  var show = function () {
    var box = document.getElementById('rigidseg-errors');
    if (box) { box.style.display = 'block'; box.textContent = 'viewer error: ' + window.rigidsegErrors.join('\n'); }
    if (document.body) document.body.setAttribute('data-rigidseg-error', '1');
  };
  if (document.body) show(); else document.addEventListener('DOMContentLoaded', show);
}
window.addEventListener('error', function (e) { rigidsegReport((e.message || 'error') + ' (line ' + (e.lineno || '?') + ')'); });
window.addEventListener('unhandledrejection', function (e) { rigidsegReport('unhandled rejection: ' + e.reason); });
