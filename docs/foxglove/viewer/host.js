// Renders studio-base's App (its exports land on `self`) as Foxglove's web build did: the web data
// sources, an app configuration in localStorage, and a layout storage holding docs/foxglove/wmr-hil.json
// (served as /layout.json) as the selected layout. The data source comes from the page's URL
// (?ds=remote-file&ds.url=… or ?ds=foxglove-websocket&ds.url=ws://…), the app's own deep links.
(async function () {
  const S = self;
  const LAYOUT_ID = "wmr-hil";
  const data = await (await fetch("/layout.json")).json();
  const now = new Date().toISOString();
  const layouts = new Map([[LAYOUT_ID, {id: LAYOUT_ID, name: "wmr-hil", permission: "CREATOR_WRITE",
    baseline: {data, savedAt: now}, working: undefined, syncInfo: undefined}]]);
  const layoutStorage = {
    async list() { return [...layouts.values()]; },
    async get(_ns, id) { return layouts.get(id); },
    async put(_ns, layout) { layouts.set(layout.id, layout); return layout; },
    async delete(_ns, id) { layouts.delete(id); },
    async importLayouts() {},
    async migrateUnnamespacedLayouts() {},
  };
  const listeners = new Map();
  const appConfiguration = {
    get(key) { const v = localStorage.getItem("cfg." + key); return v == null ? undefined : JSON.parse(v); },
    async set(key, value) {
      localStorage.setItem("cfg." + key, JSON.stringify(value));
      (listeners.get(key) || []).forEach((cb) => cb(value));
    },
    addChangeListener(key, cb) { listeners.set(key, [...(listeners.get(key) || []), cb]); },
    removeChangeListener(key, cb) { listeners.set(key, (listeners.get(key) || []).filter((c) => c !== cb)); },
  };
  for (const [k, v] of [["telemetry.telemetryEnabled", false], ["telemetry.crashReportingEnabled", false],
                        ["colorScheme", "light"], ["ui.open-dialog-startup", false]]) {
    await appConfiguration.set(k, v);
  }
  // the layout selected, panel onboarding tips seen, the left sidebar closed (the app's own storage keys)
  localStorage.setItem("studio.profile-data", JSON.stringify({currentLayoutId: LAYOUT_ID,
    onboarding: {settingsTooltipShownForPanelTypes: ["3D", "Plot", "StateTransitions", "RosOut", "RawMessages", "Tab"]}}));
  localStorage.setItem("fox.workspace", JSON.stringify({state: {sidebarItem: null, leftSidebarOpen: false}, version: 0}));
  await S.initI18n();
  await S.waitForFonts();
  const dataSources = [new S.FoxgloveWebSocketDataSourceFactory(), new S.RemoteDataSourceFactory(),
                       new S.McapLocalDataSourceFactory()];
  S.ReactDOM.render(S.React.createElement(S.App, {
    deepLinks: [window.location.href], dataSources, appConfiguration, layoutStorage,
    extensionLoaders: [], enableGlobalCss: true, enableLaunchPreferenceScreen: false,
  }), document.getElementById("root"));
  console.log("host: rendered");
})().catch((e) => console.error("host: " + ((e && e.stack) || e)));
